/*
 * ftq_exitfix.c: a work-around for a use-after-free at process exit in pythonfmu's binary (0.6.6, 0.7.0).
 *
 * The pythonfmu binary keeps its interpreter state in a global std::shared_ptr<pythonfmu::PyState>
 * and resets it from an ELF destructor (__attribute__((destructor)), run by _dl_fini).  At exit the
 * C++ static destructor of that same global runs first (registered with __cxa_atexit), frees the
 * control block, and the ELF destructor then decrements the reference count inside the freed
 * block.  glibc notices on a later free: "free(): corrupted unsorted chunks", abort, exit code 134
 * (measured in a C host, in libgfortran's fini after numpy was imported).
 *
 * The binary takes the address of that destructor from its GOT (R_X86_64_GLOB_DAT, interposable).
 * The FMU's loader (ftq_loader.c) dlopens this library with RTLD_GLOBAL before the pythonfmu
 * binary, so the static destructor becomes a no-op, and the ELF destructor's reset releases the
 * state once, properly.
 *
 * It also defines the lock every ftq-fmu FMU of a process takes to start the interpreter and to
 * instantiate (ftq_guard.c, ftq_process_lock): each FMU's loader opens its own copy of this library
 * with RTLD_GLOBAL and takes ftq_fmu_process_lock from the global scope, where the first copy
 * loaded defines it for all.
 */
#define _GNU_SOURCE
#include <pthread.h>

__attribute__((visibility("default"))) pthread_mutex_t ftq_fmu_process_lock = PTHREAD_RECURSIVE_MUTEX_INITIALIZER_NP;

/* The interpreter an FMU started from what it carries, in a link namespace of its own, because the
   host's Python is older than the FMUs' code needs (ftq_python.c, ensure_python): every later FMU of
   the process carrying the same CPython version, and every loader loaded again after its instances
   were freed, runs in it.  Link namespaces are few (glibc has 16) and never freed.  Written once,
   under ftq_fmu_process_lock; lmid 0: none started yet. */
struct ftq_shared_interpreter {
    long lmid;
    void *lib;         /* its libpython, opened in that namespace */
    char version[16];  /* "3.11" */
    pthread_key_t host_block_key;
    int have_host_block_key;
    pthread_t thread; /* the one that started it (for a debugger: it serves every thread) */
};
__attribute__((visibility("default"))) struct ftq_shared_interpreter ftq_fmu_shared_interpreter;

void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self);
void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self) { (void)self; }
