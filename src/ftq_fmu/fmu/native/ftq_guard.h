/*
 * ftq_guard.h: the checks both loaders (ftq_loader.c, FMI 2.0; ftq_loader3.c, FMI 3.0) make before
 * a host's call reaches the exporter's binary, so that a caller's mistake is an error status with a
 * logged message and never a signal in the host's process.  Defined in ftq_guard.c, linked into
 * each loader with hidden visibility (the loader exports only FMI functions and ftq_fmu_*).
 */
#ifndef FTQ_GUARD_H
#define FTQ_GUARD_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>

#pragma GCC visibility push(hidden)

/* -- resource locations -------------------------------------------------------------------------- */

/* The folder a file URI names (file:///abs, file:/abs, file://localhost/abs), %XX decoded to bytes,
   into path[]: 1, or 0 with why[]. */
int ftq_uri_folder(const char *uri, char *path, size_t size, char *why, size_t wsize);

/* path[] without trailing slashes: 1 if it is a folder, else 0 with why[] (naming ``given``). */
int ftq_is_folder(char *path, const char *given, char *why, size_t wsize);

/* The folder in a form the exporter's binary takes, into out[]: the path where it is plain, else
   /proc/self/fd/<n> of the folder opened here (*fd, closed with the instance).  1, or 0 with why[]. */
int ftq_exporter_folder(const char *path, char *out, size_t size, int *fd, char *why, size_t wsize);

/* -- the FMU's interface (resources/ftq_interface.txt, written by the build) ---------------------- */

/* a variable: its type (F: Real/Float64, I: Integer/Int32, B: Boolean, S: String), causality
   (p parameter, c calculatedParameter, s structuralParameter, i input, o output, l local,
   x independent), variability (k constant, f fixed, t tunable, d discrete, c continuous) and its
   number of values (an FMI 3.0 array: the product of its dimensions) */
struct ftq_var {
    unsigned vr;
    char type, causality, variability;
    unsigned count;
};

/* its GUID or instantiation token and its variables */
struct ftq_interface {
    char guid[512];
    size_t n;
    struct ftq_var *vars;
    unsigned max_vr;
    int *index; /* index[vr]: the variable's place in vars, -1 for none (max_vr + 1 entries) */
};

/* Read <folder>/ftq_interface.txt into in: 1, or 0 with why[]. */
int ftq_read_interface(const char *folder, struct ftq_interface *in, char *why, size_t wsize);

/* Free what ftq_read_interface allocated. */
void ftq_interface_free(struct ftq_interface *in);

/* The value references a call last passed the checks with (a host asks for the same list every
   step): the same list again, in the same phase, is not checked again. */
struct ftq_checked {
    unsigned *vr;
    size_t n, values, capacity;
    int configured;
};

/* Whether ``n`` value references vr[] (FMI 3.0, ``fmi3``: with ``values`` values in all; FMI 2.0:
   one value each) are variables of ``type`` and, with ``setting``, may be set in this phase
   (``configured``: after initialisation), and ``array`` is not NULL where values are; skipped where
   ``k`` holds the same list.  1, or 0 with why[] naming the first wrong reference and ``call``. */
int ftq_check_refs_once(struct ftq_checked *k, const struct ftq_interface *in, const char *call, const unsigned vr[],
                        size_t n, size_t values, const void *array, char type, int setting, int configured, int fmi3,
                        char *why, size_t wsize);

/* Whether s is well-formed UTF-8: what the slave's Python can take as a string. */
int ftq_utf8(const char *s);

/* -- what the host asked to be logged ------------------------------------------------------------- */

/* The host's logging choice (instantiate's loggingOn, then SetDebugLogging): the exporter always
   logs to the loader, which passes on what this says. */
struct ftq_log_filter {
    int on;
    size_t n;          /* categories asked for; none: all */
    char **categories; /* copies */
};

/* SetDebugLogging's arguments into f: 1, or 0 with why[] (a NULL array or entry; f unchanged). */
int ftq_filter_set(struct ftq_log_filter *f, int on, size_t n, const char *const cat[], const char *call, char *why,
                   size_t wsize);

/* Whether a message goes on to the host: an error always, else as the filter says. */
int ftq_filter_wants(const struct ftq_log_filter *f, int error, const char *category);

/* Free the filter's categories. */
void ftq_filter_free(struct ftq_log_filter *f);

/* -- registries of the pointers handed out (instances, FMU states) -------------------------------- */

#define FTQ_SLOTS 4096

struct ftq_registry {
    void *_Atomic slot[FTQ_SLOTS];
    void *owner[FTQ_SLOTS]; /* an FMU state's instance (freed with it) */
    int tag[FTQ_SLOTS];     /* an FMU state's phase (what the instance is in once it is set) */
    atomic_int high;        /* slots in use lie below it */
};

/* 1 if p was added (0: every slot is taken); ftq_add_owned with its owner and tag. */
int ftq_add(struct ftq_registry *r, void *p);
int ftq_add_owned(struct ftq_registry *r, void *p, void *owner, int tag);

/* Whether p is there (a NULL p never is). */
int ftq_has(struct ftq_registry *r, const void *p);

/* The tag p was added with (-1: p is not there). */
int ftq_tag(struct ftq_registry *r, const void *p);

/* 1 if p was there (and is removed). */
int ftq_remove(struct ftq_registry *r, void *p);

/* Take out one entry of ``owner``: it, or NULL when it has none left. */
void *ftq_take_owned(struct ftq_registry *r, const void *owner);

/* -- FMU state bytes (the frame of docs/FMU_STATE.md) --------------------------------------------- */

/* Whether the n bytes are an FMU state of this FMU (``guid``): 1, or 0 with why[]. */
int ftq_check_state(const void *bytes, size_t n, const char *guid, char *why, size_t wsize);

/* The phase a checked state was taken in: 0 before initialisation, 1 in it, 2 after it. */
int ftq_state_phase(const void *bytes, size_t n);

/* -- one lock for the process, times and steps ---------------------------------------------------- */

/* The lock every ftq-fmu FMU of this process takes to start the interpreter and to instantiate
   (that of the first exit fix loaded; ``folder``: this FMU's binaries folder). */
pthread_mutex_t *ftq_process_lock(const char *folder);

/* An experiment's times (fmi2SetupExperiment, fmi3EnterInitializationMode): 1, or 0 with why[]. */
int ftq_check_experiment(const char *call, int tolerance_defined, double tolerance, double start, int stop_defined,
                         double stop, char *why, size_t wsize);

/* A communication step: from a finite time by a positive finite step to a finite end.  1, or 0 with why[]. */
int ftq_check_step(const char *call, double t, double h, char *why, size_t wsize);

#pragma GCC visibility pop

#endif /* FTQ_GUARD_H */
