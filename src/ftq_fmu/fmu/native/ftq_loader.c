/*
 * ftq_loader.c: the FMI 2.0 entry points of an ftq-fmu FMU on Linux.
 *
 * A pythonfmu binary runs the slave inside an embedded CPython, but it is not linked to libpython:
 * it loads only in a process that already runs Python.  This loader is the FMU's
 * binaries/linux64/<model>.so.  On the first fmi2Instantiate it makes a CPython runtime available,
 * the first of:
 *   1. the Python already in the process, if there is one (fmpy, libcosimpy, a stdlib-only host):
 *      the FMU's code is plain Python and runs in any CPython >= 3.10;
 *   2. $FTQ_FMU_LIBPYTHON, if it is set (and then only that; see 4 for how it is started);
 *   3. the interpreter the FMU carries (a self-contained build, FTQ_CARRIED_LIB defined): the
 *      library <fmu>/resources/python/lib/FTQ_CARRIED_LIB with its trimmed standard library beside
 *      it, dlopened with RTLD_GLOBAL (the interpreter's extension modules resolve their Py* symbols
 *      in it) and started with Py_InitializeFromConfig in an isolated configuration: no
 *      environment variable (PYTHONHOME, PYTHONPATH) of the host changes it, no site, UTF-8 mode,
 *      no signal handlers (the host owns them), no byte code written, the search path set to its
 *      standard library.  A failure there is a status, never an abort: it is logged and
 *      fmi2Instantiate returns NULL (and keeps returning NULL: a half-started runtime is not reused);
 *   4. (a light build) the library recorded at build time (FTQ_LIBPYTHON), else its soname on the
 *      loader's search path (FTQ_LIBPYTHON_SONAME).  Before such a library of unknown layout is
 *      started (Py_InitializeEx) its home is chosen, the first of $PYTHONHOME, the prefix the
 *      library lies in (<prefix>/lib/libpython3.x.so) and the recorded home (FTQ_PYTHONHOME) that
 *      holds the standard library (<home>/lib/python3.x/encodings): an interpreter that finds no
 *      standard library would abort the whole host ("Fatal Python error").  With no such home it
 *      unloads the library, says which folders it looked in, and returns NULL.
 * Every call is checked first (ftq_guard.c): the instance is one this loader handed out and has not
 * freed, the call is allowed in the instance's phase (instantiated, initialisation mode, stepping,
 * terminated), its value references are variables of the FMU of the right type that may be set
 * then, times and steps are finite (steps positive), buffers are large enough, and state bytes are
 * a state of this FMU.  A caller's mistake is fmi2Error with a message naming the argument, and
 * the instance stays usable; fmi2Fatal only comes from the slave itself.  The resource location
 * may take every form FMI allows (ftq_uri_folder); pythonfmu gets it in a form its
 * constructor can take.
 * It then dlopens libftq_exitfix.so (RTLD_GLOBAL: a fix for pythonfmu's exit-time use-after-free,
 * see ftq_exitfix.c) and the pythonfmu binary next to it (<model>.pythonfmu.so), and forwards every
 * FMI call to it.  If no runtime can be started, fmi2Instantiate logs what is missing and how to
 * fix it, and returns NULL; it never crashes the host.  No Python symbol is linked: the PyConfig
 * types come from the carried version's headers, the functions from dlsym.
 *
 * Compiled by ftq_fmu.fmu.build (toolchain.compile_native) with the system C compiler, with the
 * Python start (ftq_python.c) and the checks (ftq_guard.c) it shares with ftq_loader3.c:
 *   cc -shared -fPIC -O2 -I<fmpy>/c-code [-I<python>/include -DFTQ_CARRIED_LIB=...] -DFTQ_MODEL=...
 *      ftq_loader.c ftq_python.c ftq_guard.c -ldl -lpthread
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "ftq_guard.h"
#include "ftq_python.h"

#ifndef FTQ_MODEL
#error "FTQ_MODEL (the model identifier) must be defined"
#endif

/* The FMI 2.0 Co-Simulation functions of the pythonfmu binary that the functions here forward to
   (after the checks); fmi2GetTypesPlatform and fmi2GetVersion are answered here. */
#define FTQ_FORWARDED(X)                                                                             \
    X(fmi2SetDebugLogging) X(fmi2FreeInstance) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger)     \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean)            \
    X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate)                       \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)                \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives)   \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)    \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus) X(fmi2Instantiate)

#define FTQ_POINTER(name) static name##TYPE *p_##name;
FTQ_FORWARDED(FTQ_POINTER)

static void say(const fmi2CallbackFunctions *f, fmi2String instance, fmi2Status status, const char *category,
                const char *message)
{
    if (f && f->logger)
        f->logger(f->componentEnvironment, instance ? instance : FTQ_MODEL, status, category, "%s", message);
    else
        fprintf(stderr, "%s: %s\n", instance ? instance : FTQ_MODEL, message);
}

/* Open the pythonfmu binary and resolve its entry points (ftq_start_once's ``load``). */
static int load_exporter(char *message, size_t size)
{
    void *lib = ftq_open_pythonfmu(message, size);
    if (!lib)
        return 0;
#define FTQ_RESOLVE(name)                                                                          \
    if (!(p_##name = (name##TYPE *)dlsym(lib, #name))) {                                           \
        snprintf(message, size, FTQ_MODEL ": " FTQ_MODEL ".pythonfmu.so does not export " #name);  \
        return 0;                                                                                  \
    }
    FTQ_FORWARDED(FTQ_RESOLVE)
    return 1;
}

/* ``ftq_start_once``'s report of the runtime it started: logged where the host asked for logging. */
struct start_log {
    const fmi2CallbackFunctions *functions;
    fmi2String instance;
    fmi2Boolean on;
};

static void log_start(void *ctx, const char *message)
{
    struct start_log *log = (struct start_log *)ctx;
    if (log->on)
        say(log->functions, log->instance, fmi2OK, "logAll", message);
}

/* -- instances ------------------------------------------------------------------------------------ */

/* The phases of an FMI 2.0 co-simulation instance, as far as the checks need them. */
enum phase { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, BROKEN };
static const char *const PHASES[] = {"after instantiation", "in initialisation mode", "after initialisation",
                                     "after fmi2Terminate", "after a fatal error"};
#define BIT(p) (1 << (p))
#define ANY (BIT(INSTANTIATED) | BIT(INITIALIZING) | BIT(STEPPING) | BIT(TERMINATED))

/* What the host holds as fmi2Component: the pythonfmu instance and what the checks need. */
struct instance {
    fmi2Component inner;
    char *name;
    fmi2CallbackFunctions functions; /* the host's, copied (pythonfmu keeps the pointer it is given) */
    fmi2CallbackFunctions relayed;   /* what pythonfmu gets: the same, with relay as its logger */
    struct ftq_log_filter logging;   /* what the host asked to be logged */
    atomic_uint errors;              /* errors the slave logged (relay) */
    int phase;
    int folder_fd; /* the resource folder, where pythonfmu gets it as /proc/self/fd/<n> */
    struct ftq_interface in;
    struct ftq_checked checked[8]; /* the last list each get and set (by type) passed with */
};

static struct ftq_registry instances, states;

/* Log through the instance's logger (fmi2Error unless said otherwise) and return ``status``. */
static fmi2Status refuse(struct instance *w, fmi2Status status, const char *format, ...)
{
    char message[8192];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    say(&w->functions, w->name, status, status == fmi2Error ? "logStatusError" : "logStatusWarning", message);
    return status;
}

/* pythonfmu's logger.  pythonfmu always logs here (its debug logging is on): the host's choice
   is applied here, and errors reach the host whatever it chose (pythonfmu drops every message,
   errors included, with logging off), and are counted, so that a call the slave refused through
   its log (fmi2SetFMUstate of a state it cannot use) is answered with fmi2Error.  pythonfmu passes
   each message as the format, with no arguments; a '%' in it (a path in a traceback) would make
   the host's printf-style logger read arguments that are not there: it goes on as text. */
static void relay(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                  fmi2String message, ...)
{
    struct instance *w = (struct instance *)env;
    if (!w)
        return;
    int error = status >= fmi2Error;
    if (error)
        atomic_fetch_add(&w->errors, 1u);
    if (ftq_filter_wants(&w->logging, error, category) && w->functions.logger)
        w->functions.logger(w->functions.componentEnvironment, instance, status, category, "%s",
                            message ? message : "");
}

/* The instance behind c for ``call`` in one of the phases ``allowed``, or NULL after saying why:
   no instance (NULL, unknown or freed) or the wrong phase. */
static struct instance *instance_for(fmi2Component c, const char *call, int allowed)
{
    struct instance *w = (struct instance *)c;
    if (!ftq_has(&instances, w)) {
        fprintf(stderr, FTQ_MODEL ": %s called with %s instance (%p): refused with fmi2Error\n", call,
                c ? "an unknown or freed" : "a NULL", c);
        return NULL;
    }
    ftq_thread_ready(); /* before pythonfmu runs Python on this thread */
    if (!(allowed & BIT(w->phase))) {
        refuse(w, fmi2Error, "%s: %s is not allowed %s", w->name, call, PHASES[w->phase]);
        return NULL;
    }
    return w;
}

/* The start of every function that takes an instance: w, or fmi2Error returned. */
#define INSTANCE(call, allowed)                                                                    \
    struct instance *w = instance_for(c, call, allowed);                                           \
    if (!w)                                                                                        \
        return fmi2Error;

/* The slave's answer: a fatal one leaves the instance usable for fmi2FreeInstance only. */
static fmi2Status track(struct instance *w, fmi2Status status)
{
    if (status == fmi2Fatal)
        w->phase = BROKEN;
    return status;
}

static void release(struct instance *w)
{
    if (w->folder_fd >= 0)
        close(w->folder_fd);
    ftq_interface_free(&w->in);
    for (int i = 0; i < 8; ++i)
        free(w->checked[i].vr);
    ftq_filter_free(&w->logging);
    free(w->name);
    free(w);
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char message[8192] = "";
    const char *name = instanceName ? instanceName : FTQ_MODEL;
    if (!functions || !functions->logger) {
        fprintf(stderr, "%s: fmi2Instantiate: %s is NULL: refused (FMI 2.0 requires a logger)\n", name,
                functions ? "functions->logger" : "the callback functions pointer");
        return NULL;
    }
#define REFUSE(...)                                                                                \
    do {                                                                                           \
        snprintf(message, sizeof message, __VA_ARGS__);                                            \
        say(functions, name, fmi2Error, "logStatusError", message);                                \
        return NULL;                                                                               \
    } while (0)
    if (!instanceName)
        REFUSE(FTQ_MODEL ": fmi2Instantiate: instanceName is NULL");
    if (fmuType != fmi2CoSimulation)
        REFUSE("%s: fmi2Instantiate: fmuType is %d; " FTQ_MODEL " is a co-simulation FMU only (fmi2CoSimulation = 1)",
               name, (int)fmuType);
    char folder[4096], why[8192];
    if (!ftq_uri_folder(fmuResourceLocation, folder, sizeof folder, why, sizeof why) ||
        !ftq_is_folder(folder, fmuResourceLocation, why, sizeof why))
        REFUSE("%s: fmi2Instantiate: %s", name, why);
    struct instance *w = (struct instance *)calloc(1, sizeof *w);
    if (!w || !(w->name = strdup(instanceName))) {
        free(w);
        REFUSE("%s: fmi2Instantiate: out of memory", name);
    }
    w->folder_fd = -1;
    memcpy((void *)&w->functions, functions, sizeof *functions);
    memcpy((void *)&w->relayed, functions, sizeof *functions);
    *(fmi2CallbackLogger *)&w->relayed.logger = relay;
    *(fmi2ComponentEnvironment *)&w->relayed.componentEnvironment = w;
    w->logging.on = loggingOn;
    if (!ftq_read_interface(folder, &w->in, why, sizeof why)) {
        release(w);
        REFUSE("%s: fmi2Instantiate: %s", name, why);
    }
    if (!fmuGUID || strcmp(fmuGUID, w->in.guid) != 0) {
        snprintf(message, sizeof message, "%s: fmi2Instantiate: the GUID %s is not this FMU's (%s)", name,
                 fmuGUID ? fmuGUID : "(NULL)", w->in.guid);
        release(w);
        say(functions, name, fmi2Error, "logStatusError", message);
        return NULL;
    }
    char handed[4200];
    if (!ftq_exporter_folder(folder, handed, sizeof handed - 8, &w->folder_fd, why, sizeof why)) {
        release(w);
        REFUSE("%s: fmi2Instantiate: %s", name, why);
    }
    char location[4300];
    snprintf(location, sizeof location, "file://%s", handed);
    struct start_log log = {functions, instanceName, loggingOn};
    if (!ftq_start_once(load_exporter, log_start, &log, message, sizeof message)) {
        release(w);
        say(functions, name, fmi2Error, "logStatusError", message);
        return NULL;
    }
    char dir[4096] = "";
    ftq_own_folder(dir, sizeof dir);
    pthread_mutex_t *lock = ftq_process_lock(dir); /* one instantiation at a time in the process */
    pthread_mutex_lock(lock);
    ftq_thread_ready();
    fmi2Component c = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, location, &w->relayed, visible, fmi2True);
    if (c)
        ftq_forget_repeated_path(); /* the folder it put in sys.path again */
    pthread_mutex_unlock(lock);
    if (!c) {
        release(w);
        say(functions, name, fmi2Error, "logStatusError",
            FTQ_MODEL ": the Python slave could not be instantiated (its error is logged above)");
        return NULL;
    }
    w->inner = c;
    if (!ftq_add(&instances, w)) {
        p_fmi2FreeInstance(c);
        release(w);
        REFUSE("%s: fmi2Instantiate: more than %d instances of " FTQ_MODEL " at once", name, FTQ_SLOTS);
    }
    return (fmi2Component)w;
#undef REFUSE
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    struct instance *w = (struct instance *)c;
    if (!ftq_remove(&instances, w)) {
        if (c)
            fprintf(stderr, FTQ_MODEL ": fmi2FreeInstance called with an unknown or freed instance (%p): ignored\n", c);
        return;
    }
    ftq_thread_ready(); /* its destructor runs Python */
    /* pythonfmu's destructor crashes (PySlaveInstance::clearLogBuffer) on log messages still queued,
       as an instance freed before initialisation has (measured): an empty get passes them on first */
    fmi2Real none = 0;
    fmi2ValueReference no = 0;
    for (fmi2FMUstate left; (left = (fmi2FMUstate)ftq_take_owned(&states, w));) /* its states go with it */
        p_fmi2FreeFMUstate(w->inner, &left);
    if (w->phase != BROKEN)
        p_fmi2GetReal(w->inner, &no, 0, &none);
    p_fmi2FreeInstance(w->inner);
    release(w);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    INSTANCE("fmi2SetDebugLogging", ANY)
    char why[512];
    if (!ftq_filter_set(&w->logging, on, n, cat, "fmi2SetDebugLogging", why, sizeof why))
        return refuse(w, fmi2Error, "%s: %s", w->name, why);
    return fmi2OK; /* the filter is relay's: the exporter itself keeps logging everything to it */
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                                           fmi2Boolean stopDef, fmi2Real t1)
{
    INSTANCE("fmi2SetupExperiment", BIT(INSTANTIATED))
    char why[512];
    if (!ftq_check_experiment("fmi2SetupExperiment", tolDef, tol, t0, stopDef, t1, why, sizeof why))
        return refuse(w, fmi2Error, "%s: %s", w->name, why);
    return track(w, p_fmi2SetupExperiment(w->inner, tolDef, tol, t0, stopDef, t1));
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    INSTANCE("fmi2EnterInitializationMode", BIT(INSTANTIATED))
    fmi2Status s = track(w, p_fmi2EnterInitializationMode(w->inner));
    if (s <= fmi2Warning)
        w->phase = INITIALIZING;
    return s;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    INSTANCE("fmi2ExitInitializationMode", BIT(INITIALIZING))
    fmi2Status s = track(w, p_fmi2ExitInitializationMode(w->inner));
    if (s <= fmi2Warning)
        w->phase = STEPPING;
    return s;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    INSTANCE("fmi2Terminate", BIT(INITIALIZING) | BIT(STEPPING))
    fmi2Status s = track(w, p_fmi2Terminate(w->inner));
    if (s <= fmi2Warning)
        w->phase = TERMINATED;
    return s;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    INSTANCE("fmi2Reset", ANY)
    fmi2Status s = track(w, p_fmi2Reset(w->inner));
    if (s <= fmi2Warning)
        w->phase = INSTANTIATED;
    return s;
}

/* Get and set: the value references checked against the FMU's interface first. */
#define FTQ_GET(Type, code, slot, ValueType)                                                             \
    FMI2_Export fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,       \
                                         ValueType v[])                                                  \
    {                                                                                                    \
        INSTANCE("fmi2Get" #Type, ANY)                                                                   \
        char why[1024];                                                                                  \
        if (!ftq_check_refs_once(&w->checked[slot], &w->in, "fmi2Get" #Type, vr, n, 0, v, code, 0, 0, 0, \
                                 why, sizeof why))                                                       \
            return refuse(w, fmi2Error, "%s: %s", w->name, why);                                         \
        return n ? track(w, p_fmi2Get##Type(w->inner, vr, n, v)) : fmi2OK;                               \
    }
#define FTQ_SET(Type, code, slot, ValueType)                                                           \
    FMI2_Export fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,     \
                                         const ValueType v[])                                          \
    {                                                                                                  \
        INSTANCE("fmi2Set" #Type, BIT(INSTANTIATED) | BIT(INITIALIZING) | BIT(STEPPING))               \
        char why[1024];                                                                                \
        if (!ftq_check_refs_once(&w->checked[4 + slot], &w->in, "fmi2Set" #Type, vr, n, 0, v, code, 1, \
                                 w->phase == STEPPING, 0, why, sizeof why))                            \
            return refuse(w, fmi2Error, "%s: %s", w->name, why);                                       \
        if (code == 'S')                                                                               \
            for (size_t i = 0; i < n; ++i)                                                             \
                if (!((const char *const *)v)[i] || !ftq_utf8(((const char *const *)v)[i]))            \
                    return refuse(w, fmi2Error, "%s: fmi2SetString: value[%zu] is %s", w->name, i,     \
                                  ((const char *const *)v)[i] ? "not UTF-8" : "NULL");                 \
        return n ? track(w, p_fmi2Set##Type(w->inner, vr, n, v)) : fmi2OK;                             \
    }
FTQ_GET(Real, 'F', 0, fmi2Real)
FTQ_GET(Integer, 'I', 1, fmi2Integer)
FTQ_GET(Boolean, 'B', 2, fmi2Boolean)
FTQ_GET(String, 'S', 3, fmi2String)
FTQ_SET(Real, 'F', 0, fmi2Real)
FTQ_SET(Integer, 'I', 1, fmi2Integer)
FTQ_SET(Boolean, 'B', 2, fmi2Boolean)
FTQ_SET(String, 'S', 3, fmi2String)

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    INSTANCE("fmi2DoStep", BIT(STEPPING))
    char why[512];
    if (!ftq_check_step("fmi2DoStep", t, h, why, sizeof why))
        return refuse(w, fmi2Error, "%s: %s", w->name, why);
    return track(w, p_fmi2DoStep(w->inner, t, h, noSetPrior));
}

/* -- FMU state -------------------------------------------------------------------------------- */

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    INSTANCE("fmi2GetFMUstate", ANY)
    if (!s)
        return refuse(w, fmi2Error, "%s: fmi2GetFMUstate: FMUstate is NULL", w->name);
    int reuse = *s && ftq_has(&states, *s); /* FMI 2.0: a state given back is overwritten */
    fmi2FMUstate fresh = NULL;
    fmi2Status status = track(w, p_fmi2GetFMUstate(w->inner, &fresh));
    if (status > fmi2Warning || !fresh)
        return status > fmi2Warning ? status : refuse(w, fmi2Error, "%s: fmi2GetFMUstate: no state", w->name);
    if (reuse) {
        ftq_remove(&states, *s);
        p_fmi2FreeFMUstate(w->inner, s);
    }
    if (!ftq_add_owned(&states, fresh, w, w->phase)) {
        p_fmi2FreeFMUstate(w->inner, &fresh);
        return refuse(w, fmi2Error, "%s: fmi2GetFMUstate: more than %d FMU states at once", w->name, FTQ_SLOTS);
    }
    *s = fresh;
    return status;
}

#define STATE(call, s)                                                                                            \
    if (!ftq_has(&states, s))                                                                                     \
        return refuse(w, fmi2Error, "%s: %s: FMUstate %p is not a state of this FMU (unknown or freed)", w->name, \
                      call, (void *)(s));

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    INSTANCE("fmi2SetFMUstate", ANY)
    STATE("fmi2SetFMUstate", s)
    int phase = ftq_tag(&states, s);
    unsigned before = atomic_load(&w->errors);
    fmi2Status status = track(w, p_fmi2SetFMUstate(w->inner, s));
    if (status <= fmi2Warning && atomic_load(&w->errors) != before) /* the slave refused it (logged) */
        return refuse(w, fmi2Error, "%s: fmi2SetFMUstate: the state was not set (the reason is logged above)",
                      w->name);
    if (status <= fmi2Warning && phase >= 0 && w->phase != BROKEN)
        w->phase = phase; /* the instance is where the state was taken: initialised or not */
    return status;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    INSTANCE("fmi2FreeFMUstate", ANY | BIT(BROKEN))
    if (!s)
        return refuse(w, fmi2Error, "%s: fmi2FreeFMUstate: FMUstate is NULL", w->name);
    if (!*s)
        return fmi2OK;
    STATE("fmi2FreeFMUstate", *s)
    ftq_remove(&states, *s);
    fmi2Status status = p_fmi2FreeFMUstate(w->inner, s);
    *s = NULL; /* FMI: the pointer is NULL afterwards */
    return status;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    INSTANCE("fmi2SerializedFMUstateSize", ANY)
    if (!size)
        return refuse(w, fmi2Error, "%s: fmi2SerializedFMUstateSize: size is NULL", w->name);
    STATE("fmi2SerializedFMUstateSize", s)
    return track(w, p_fmi2SerializedFMUstateSize(w->inner, s, size));
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{
    INSTANCE("fmi2SerializeFMUstate", ANY)
    STATE("fmi2SerializeFMUstate", s)
    size_t need = 0;
    fmi2Status status = track(w, p_fmi2SerializedFMUstateSize(w->inner, s, &need));
    if (status > fmi2Warning)
        return status;
    if (!b || size < need)
        return refuse(w, fmi2Error,
                      "%s: fmi2SerializeFMUstate: the buffer %s; the state needs %zu bytes (fmi2SerializedFMUstateSize)",
                      w->name, b ? "is too small" : "is NULL", need);
    return track(w, p_fmi2SerializeFMUstate(w->inner, s, b, need)); /* pythonfmu copies ``size`` bytes */
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s)
{
    INSTANCE("fmi2DeSerializeFMUstate", ANY)
    if (!s)
        return refuse(w, fmi2Error, "%s: fmi2DeSerializeFMUstate: FMUstate is NULL", w->name);
    char why[1024];
    if (!ftq_check_state(b, size, w->in.guid, why, sizeof why))
        return refuse(w, fmi2Error, "%s: fmi2DeSerializeFMUstate: %s", w->name, why);
    fmi2FMUstate fresh = NULL;
    fmi2Status status = track(w, p_fmi2DeSerializeFMUstate(w->inner, b, size, &fresh));
    if (status > fmi2Warning)
        return status;
    /* the slave reads the payload as data; what it cannot read becomes a state that serializes to
       nothing (block.py): refused here, so that it is never set */
    size_t back = 0;
    if (!fresh || p_fmi2SerializedFMUstateSize(w->inner, fresh, &back) > fmi2Warning || back == 0) {
        if (fresh)
            p_fmi2FreeFMUstate(w->inner, &fresh);
        return refuse(w, fmi2Error, "%s: fmi2DeSerializeFMUstate: the state's payload is not a state of this FMU",
                      w->name);
    }
    if (!ftq_add_owned(&states, fresh, w, ftq_state_phase(b, size))) {
        p_fmi2FreeFMUstate(w->inner, &fresh);
        return refuse(w, fmi2Error, "%s: fmi2DeSerializeFMUstate: more than %d FMU states at once", w->name,
                      FTQ_SLOTS);
    }
    *s = fresh;
    return status;
}

/* -- what this FMU does not provide ------------------------------------------------------------ */

/* A call this FMU provides nothing for: fmi2Error, saying why. */
static fmi2Status not_provided(fmi2Component c, const char *call, const char *why)
{
    INSTANCE(call, ANY)
    return refuse(w, fmi2Error, "%s: %s: not provided (%s)", w->name, call, why);
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                                    fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real v[])
{
    (void)vr, (void)n, (void)order, (void)v;
    return not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real v[])
{
    (void)vr, (void)n, (void)order, (void)v;
    return not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    INSTANCE("fmi2CancelStep", ANY)
    return refuse(w, fmi2Error, "%s: fmi2CancelStep: no step is pending (steps are not asynchronous)", w->name);
}

#define FTQ_STATUS(Kind, ValueType)                                                                       \
    FMI2_Export fmi2Status fmi2Get##Kind(fmi2Component c, const fmi2StatusKind k, ValueType *v)           \
    {                                                                                                     \
        INSTANCE("fmi2Get" #Kind, ANY)                                                                    \
        if (!v)                                                                                           \
            return refuse(w, fmi2Error, "%s: fmi2Get" #Kind ": value is NULL", w->name);                  \
        if ((int)k < (int)fmi2DoStepStatus || (int)k > (int)fmi2Terminated)                               \
            return refuse(w, fmi2Error, "%s: fmi2Get" #Kind ": unknown status kind %d", w->name, (int)k); \
        return track(w, p_fmi2Get##Kind(w->inner, k, v));                                                 \
    }
FTQ_STATUS(Status, fmi2Status)
FTQ_STATUS(RealStatus, fmi2Real)
FTQ_STATUS(IntegerStatus, fmi2Integer)
FTQ_STATUS(BooleanStatus, fmi2Boolean)
FTQ_STATUS(StringStatus, fmi2String)
