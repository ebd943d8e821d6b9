/*
 * ftq_python.h: the Python start both loaders (ftq_loader.c, FMI 2.0; ftq_loader3.c, FMI 3.0)
 * share, defined in ftq_python.c and linked into each loader: the ftq_ functions with hidden
 * visibility, ftq_fmu_* exported (a master asks a loader for them by dlsym).
 */
#ifndef FTQ_PYTHON_H
#define FTQ_PYTHON_H

#include <stddef.h>

#pragma GCC visibility push(hidden)

/* What both loaders' instantiate functions do first, once per process, under the process lock:
   make a runtime available, tell ``started`` (with ``ctx``) what was started, then ``load`` the
   exporter's binary.  A failure is remembered and never retried.  1 when ready; else 0 with the
   reason in message[]. */
int ftq_start_once(int (*load)(char *, size_t), void (*started)(void *, const char *), void *ctx, char *message,
                   size_t size);

/* dlopen the exit fix and <FTQ_MODEL>.pythonfmu.so beside this binary (in the FMU's own link
   namespace where it has one): the exporter's handle, or NULL with message[]. */
void *ftq_open_pythonfmu(char *message, size_t size);

/* The folder of this binary into dir[] (with its trailing slash); 0 if it cannot locate itself. */
int ftq_own_folder(char *dir, size_t size);

/* Before the FMU's own interpreter (if it has one) first runs Python on the calling thread. */
void ftq_thread_ready(void);

/* After the exporter's instantiate (under the process lock): the resources folder it put in front
   of sys.path again is taken back. */
void ftq_forget_repeated_path(void);

#pragma GCC visibility pop

/* For a master that steps FMUs on threads: the link namespace of this FMU's own interpreter, 0 if
   it runs in the host's, -1 before one is started. */
__attribute__((visibility("default"))) long ftq_fmu_interpreter(void);

/* For a master that calls this FMU several times in a row from a thread of its own: take the lock
   of the FMU's own interpreter (a token for ftq_fmu_leave; -1: nothing to take), and drop it. */
__attribute__((visibility("default"))) int ftq_fmu_enter(void);
__attribute__((visibility("default"))) void ftq_fmu_leave(int token);

#endif /* FTQ_PYTHON_H */
