/*
 * ftq_exitfix.c: a work-around for a use-after-free at process exit in pythonfmu 0.7.0's binary.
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
 * state once, properly.  Nothing else is defined here.
 */
void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self);
void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self) { (void)self; }
