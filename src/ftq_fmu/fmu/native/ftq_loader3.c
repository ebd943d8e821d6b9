/*
 * ftq_loader3.c: the FMI 3.0 entry points of an ftq-fmu FMU on Linux (binaries/x86_64-linux/<model>.so).
 *
 * The FMI 3.0 twin of ftq_loader.c: pythonfmu3's binary, like pythonfmu's, is not linked to
 * libpython and loads only in a process that already runs Python.  On the first
 * fmi3InstantiateCoSimulation this loader makes a CPython runtime available (ensure_python in
 * ftq_python.c: the host's own, $FTQ_FMU_LIBPYTHON, the interpreter the FMU carries, or the one
 * recorded at build time), opens the exit fix and pythonfmu3's binary beside it
 * (<model>.pythonfmu.so), and forwards every FMI 3.0 call to it.  A failure is logged through the
 * host's logMessage and fmi3InstantiateCoSimulation returns NULL; the host never crashes.
 *
 * Every call is checked first (ftq_guard.c), as in ftq_loader.c: the instance is one this loader
 * handed out and has not freed, the call is allowed in its phase, value references and the number
 * of values match the FMU's interface (an array parameter is one reference with several values),
 * times and steps are finite (steps positive), out-pointers are not NULL, buffers are large enough
 * and state bytes are a state of this FMU.  A caller's mistake is fmi3Error with a message naming
 * the argument, and the instance stays usable.  What a co-simulation FMU without clocks, event
 * mode, directional derivatives or variables of the other types offers nothing for (Model Exchange,
 * Scheduled Execution, clocks, configuration mode...) answers fmi3Error with a message, without
 * reaching pythonfmu3.  The host's logMessage may be NULL (FMI 3.0 allows it): pythonfmu3 always
 * gets this loader's relay.
 *
 * Compiled as ftq_loader.c is, with ftq_python.c and ftq_guard.c:
 *   cc -shared -fPIC -O2 -I<fmpy>/c-code [-I<python>/include -DFTQ_CARRIED_LIB=...] -DFTQ_MODEL=...
 *      ftq_loader3.c ftq_python.c ftq_guard.c -ldl -lpthread
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fmi3Functions.h"
#include "ftq_guard.h"
#include "ftq_python.h"

#ifndef FTQ_MODEL
#error "FTQ_MODEL (the model identifier) must be defined"
#endif

/* The FMI 3.0 functions of pythonfmu3's binary that the functions here forward to (after the
   checks); the rest are answered here. */
#define FTQ_FORWARDED(X)                                                                                    \
    X(fmi3SetDebugLogging) X(fmi3FreeInstance) X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) \
    X(fmi3Terminate) X(fmi3Reset) X(fmi3GetFloat64) X(fmi3GetInt32)                                         \
    X(fmi3GetBoolean) X(fmi3GetString) X(fmi3SetFloat64) X(fmi3SetInt32) X(fmi3SetBoolean) X(fmi3SetString) \
    X(fmi3GetFMUState) X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize)                 \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3DoStep) X(fmi3InstantiateCoSimulation)

#define FTQ_POINTER(name) static name##TYPE *p_##name;
FTQ_FORWARDED(FTQ_POINTER)

static void say(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, fmi3Status status, const char *category,
                const char *message)
{
    if (log)
        log(env, status, category, message);
    else
        fprintf(stderr, "%s: %s\n", FTQ_MODEL, message);
}

/* Open pythonfmu3's binary and resolve its entry points (ftq_start_once's ``load``). */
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
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    fmi3Boolean on;
};

static void log_start(void *ctx, const char *message)
{
    struct start_log *s = (struct start_log *)ctx;
    if (s->on)
        say(s->log, s->env, fmi3OK, "logAll", message);
}

/* -- instances ------------------------------------------------------------------------------------ */

/* The phases of an FMI 3.0 co-simulation instance, as far as the checks need them. */
enum phase { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, BROKEN };
static const char *const PHASES[] = {"after instantiation", "in initialisation mode", "after initialisation",
                                     "after fmi3Terminate", "after a fatal error"};
#define BIT(p) (1 << (p))
#define ANY (BIT(INSTANTIATED) | BIT(INITIALIZING) | BIT(STEPPING) | BIT(TERMINATED))

/* What the host holds as fmi3Instance: pythonfmu3's instance and what the checks need. */
struct instance {
    fmi3Instance inner;
    char *name;
    fmi3LogMessageCallback log; /* the host's (may be NULL); pythonfmu3 logs through relay */
    fmi3InstanceEnvironment env;
    struct ftq_log_filter logging; /* what the host asked to be logged */
    atomic_uint errors;  /* errors the slave logged (relay) */
    int phase;
    int folder_fd;
    struct ftq_interface in;
    struct ftq_checked checked[8]; /* the last list each get and set (by type) passed with */
};

static struct ftq_registry instances, states;

/* pythonfmu3's logMessage, as in ftq_loader.c: pythonfmu3 always logs here; the host's choice is
   applied here, errors reach the host (where it has a logMessage) whatever it chose, and are
   counted (a state the slave refused makes fmi3SetFMUState an error). */
static void relay(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    struct instance *w = (struct instance *)env;
    if (!w)
        return;
    int error = status >= fmi3Error;
    if (error)
        atomic_fetch_add(&w->errors, 1u);
    if (ftq_filter_wants(&w->logging, error, category) && w->log)
        w->log(w->env, status, category, message);
}

/* Log through the instance's logMessage (fmi3Error unless said otherwise) and return ``status``. */
static fmi3Status refuse(struct instance *w, fmi3Status status, const char *format, ...)
{
    char message[8192];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    say(w->log, w->env, status, status == fmi3Error ? "logStatusError" : "logStatusWarning", message);
    return status;
}

/* The instance behind c for ``call`` in one of the phases ``allowed``, or NULL after saying why:
   no instance (NULL, unknown or freed) or the wrong phase. */
static struct instance *instance_for(fmi3Instance c, const char *call, int allowed)
{
    struct instance *w = (struct instance *)c;
    if (!ftq_has(&instances, w)) {
        fprintf(stderr, FTQ_MODEL ": %s called with %s instance (%p): refused with fmi3Error\n", call,
                c ? "an unknown or freed" : "a NULL", c);
        return NULL;
    }
    ftq_thread_ready(); /* before pythonfmu runs Python on this thread */
    if (!(allowed & BIT(w->phase))) {
        refuse(w, fmi3Error, "%s: %s is not allowed %s", w->name, call, PHASES[w->phase]);
        return NULL;
    }
    return w;
}

/* The start of every function that takes an instance: w, or fmi3Error returned. */
#define INSTANCE(call, allowed)                                                                    \
    struct instance *w = instance_for(c, call, allowed);                                           \
    if (!w)                                                                                        \
        return fmi3Error;

/* The slave's answer: a fatal one leaves the instance usable for fmi3FreeInstance only. */
static fmi3Status track(struct instance *w, fmi3Status status)
{
    if (status == fmi3Fatal)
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

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate)
{
    char message[8192] = "", why[8192];
    const char *name = instanceName ? instanceName : FTQ_MODEL;
#define REFUSE(...)                                                                                \
    do {                                                                                           \
        snprintf(message, sizeof message, __VA_ARGS__);                                            \
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);                \
        return NULL;                                                                               \
    } while (0)
    if (!instanceName)
        REFUSE(FTQ_MODEL ": fmi3InstantiateCoSimulation: instanceName is NULL");
    if (eventModeUsed)
        REFUSE("%s: fmi3InstantiateCoSimulation: eventModeUsed is true; " FTQ_MODEL " has no event mode "
               "(hasEventMode is false)", name);
    if (nRequiredIntermediateVariables && !requiredIntermediateVariables)
        REFUSE("%s: fmi3InstantiateCoSimulation: requiredIntermediateVariables is NULL for %zu references", name,
               nRequiredIntermediateVariables);
    if (!resourcePath)
        REFUSE("%s: fmi3InstantiateCoSimulation: resourcePath is NULL; " FTQ_MODEL " needs its resources", name);
    char folder[4096];
    if (strlen(resourcePath) >= sizeof folder)
        REFUSE("%s: fmi3InstantiateCoSimulation: resourcePath is longer than %zu bytes", name, sizeof folder - 1);
    snprintf(folder, sizeof folder, "%s", resourcePath);
    if (strncasecmp(resourcePath, "file:", 5) == 0) { /* a URI where a path belongs: taken as FMI 2.0's */
        struct stat st;
        if (stat(resourcePath, &st) != 0 && !ftq_uri_folder(resourcePath, folder, sizeof folder, why, sizeof why))
            REFUSE("%s: fmi3InstantiateCoSimulation: %s", name, why);
    }
    if (folder[0] != '/')
        REFUSE("%s: fmi3InstantiateCoSimulation: resourcePath \"%s\" is not an absolute path", name, resourcePath);
    if (!ftq_is_folder(folder, resourcePath, why, sizeof why))
        REFUSE("%s: fmi3InstantiateCoSimulation: %s", name, why);
    struct instance *w = (struct instance *)calloc(1, sizeof *w);
    if (!w || !(w->name = strdup(instanceName))) {
        free(w);
        REFUSE("%s: fmi3InstantiateCoSimulation: out of memory", name);
    }
    w->folder_fd = -1;
    w->log = logMessage;
    w->env = instanceEnvironment;
    w->logging.on = loggingOn;
    if (!ftq_read_interface(folder, &w->in, why, sizeof why)) {
        release(w);
        REFUSE("%s: fmi3InstantiateCoSimulation: %s", name, why);
    }
    if (!instantiationToken || strcmp(instantiationToken, w->in.guid) != 0) {
        snprintf(message, sizeof message, "%s: fmi3InstantiateCoSimulation: the instantiation token %s is not this "
                 "FMU's (%s)", name, instantiationToken ? instantiationToken : "(NULL)", w->in.guid);
        release(w);
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
        return NULL;
    }
    char handed[4200];
    if (!ftq_exporter_folder(folder, handed, sizeof handed - 8, &w->folder_fd, why, sizeof why)) {
        release(w);
        REFUSE("%s: fmi3InstantiateCoSimulation: %s", name, why);
    }
    strcat(handed, "/"); /* FMI 3.0: a resource path ends with a separator */
    struct start_log log = {logMessage, instanceEnvironment, loggingOn};
    if (!ftq_start_once(load_exporter, log_start, &log, message, sizeof message)) {
        release(w);
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
        return NULL;
    }
    char dir[4096] = "";
    ftq_own_folder(dir, sizeof dir);
    pthread_mutex_t *lock = ftq_process_lock(dir); /* one instantiation at a time in the process */
    pthread_mutex_lock(lock);
    ftq_thread_ready();
    fmi3Instance c = p_fmi3InstantiateCoSimulation(instanceName, instantiationToken, handed, visible, fmi3True,
                                                   eventModeUsed, earlyReturnAllowed, requiredIntermediateVariables,
                                                   nRequiredIntermediateVariables, w, relay, intermediateUpdate);
    if (c)
        ftq_forget_repeated_path(); /* the folder it put in sys.path again */
    pthread_mutex_unlock(lock);
    if (!c) {
        release(w);
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError",
            FTQ_MODEL ": the Python slave could not be instantiated (its error is logged above)");
        return NULL;
    }
    w->inner = c;
    if (!ftq_add(&instances, w)) {
        p_fmi3FreeInstance(c);
        release(w);
        REFUSE("%s: fmi3InstantiateCoSimulation: more than %d instances of " FTQ_MODEL " at once", name, FTQ_SLOTS);
    }
    return (fmi3Instance)w;
#undef REFUSE
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                                      fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    say(logMessage, env, fmi3Error, "logStatusError", FTQ_MODEL " is a co-simulation FMU only");
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    say(logMessage, env, fmi3Error, "logStatusError", FTQ_MODEL " is a co-simulation FMU only");
    return NULL;
}

FMI3_Export void fmi3FreeInstance(fmi3Instance c)
{
    struct instance *w = (struct instance *)c;
    if (!ftq_remove(&instances, w)) {
        if (c)
            fprintf(stderr, FTQ_MODEL ": fmi3FreeInstance called with an unknown or freed instance (%p): ignored\n", c);
        return;
    }
    ftq_thread_ready(); /* its destructor runs Python */
    /* as in ftq_loader.c: queued log messages are passed on before the instance is destroyed */
    fmi3Float64 none = 0;
    fmi3ValueReference no = 0;
    for (fmi3FMUState left; (left = (fmi3FMUState)ftq_take_owned(&states, w));) /* its states go with it */
        p_fmi3FreeFMUState(w->inner, &left);
    if (w->phase != BROKEN)
        p_fmi3GetFloat64(w->inner, &no, 0, &none, 0);
    p_fmi3FreeInstance(w->inner);
    release(w);
}

FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[])
{
    INSTANCE("fmi3SetDebugLogging", ANY)
    char why[512];
    if (!ftq_filter_set(&w->logging, on, n, cat, "fmi3SetDebugLogging", why, sizeof why))
        return refuse(w, fmi3Error, "%s: %s", w->name, why);
    return fmi3OK; /* the filter is relay's: the exporter itself keeps logging everything to it */
}

FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
                                                   fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 t1)
{
    INSTANCE("fmi3EnterInitializationMode", BIT(INSTANTIATED))
    char why[512];
    if (!ftq_check_experiment("fmi3EnterInitializationMode", tolDef, tol, t0, stopDef, t1, why, sizeof why))
        return refuse(w, fmi3Error, "%s: %s", w->name, why);
    fmi3Status s = track(w, p_fmi3EnterInitializationMode(w->inner, tolDef, tol, t0, stopDef, t1));
    if (s <= fmi3Warning)
        w->phase = INITIALIZING;
    return s;
}

FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    INSTANCE("fmi3ExitInitializationMode", BIT(INITIALIZING))
    fmi3Status s = track(w, p_fmi3ExitInitializationMode(w->inner));
    if (s <= fmi3Warning)
        w->phase = STEPPING;
    return s;
}

FMI3_Export fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    INSTANCE("fmi3EnterStepMode", BIT(STEPPING))
    return fmi3OK; /* no event mode: the instance is in step mode from fmi3ExitInitializationMode on */
}

FMI3_Export fmi3Status fmi3Terminate(fmi3Instance c)
{
    INSTANCE("fmi3Terminate", BIT(INITIALIZING) | BIT(STEPPING))
    fmi3Status s = track(w, p_fmi3Terminate(w->inner));
    if (s <= fmi3Warning)
        w->phase = TERMINATED;
    return s;
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance c)
{
    INSTANCE("fmi3Reset", ANY)
    fmi3Status s = track(w, p_fmi3Reset(w->inner));
    if (s <= fmi3Warning)
        w->phase = INSTANTIATED;
    return s;
}

/* Get and set: value references and the number of values checked against the interface. */
#define FTQ_GET(Type, code, slot, ValueType)                                                                   \
    FMI3_Export fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,              \
                                         ValueType v[], size_t nv)                                             \
    {                                                                                                          \
        INSTANCE("fmi3Get" #Type, ANY)                                                                         \
        char why[1024];                                                                                        \
        if (!ftq_check_refs_once(&w->checked[slot], &w->in, "fmi3Get" #Type, vr, n, nv, v, code, 0, 0, 1, why, \
                                 sizeof why))                                                                  \
            return refuse(w, fmi3Error, "%s: %s", w->name, why);                                               \
        return n ? track(w, p_fmi3Get##Type(w->inner, vr, n, v, nv)) : fmi3OK;                                 \
    }
#define FTQ_SET(Type, code, slot, ValueType)                                                            \
    FMI3_Export fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,       \
                                         const ValueType v[], size_t nv)                                \
    {                                                                                                   \
        INSTANCE("fmi3Set" #Type, BIT(INSTANTIATED) | BIT(INITIALIZING) | BIT(STEPPING))                \
        char why[1024];                                                                                 \
        if (!ftq_check_refs_once(&w->checked[4 + slot], &w->in, "fmi3Set" #Type, vr, n, nv, v, code, 1, \
                                 w->phase == STEPPING, 1, why, sizeof why))                             \
            return refuse(w, fmi3Error, "%s: %s", w->name, why);                                        \
        if (code == 'S')                                                                                \
            for (size_t i = 0; i < nv; ++i)                                                             \
                if (!((const char *const *)v)[i] || !ftq_utf8(((const char *const *)v)[i]))             \
                    return refuse(w, fmi3Error, "%s: fmi3SetString: values[%zu] is %s", w->name, i,     \
                                  ((const char *const *)v)[i] ? "not UTF-8" : "NULL");                  \
        return n ? track(w, p_fmi3Set##Type(w->inner, vr, n, v, nv)) : fmi3OK;                          \
    }
FTQ_GET(Float64, 'F', 0, fmi3Float64)
FTQ_GET(Int32, 'I', 1, fmi3Int32)
FTQ_GET(Boolean, 'B', 2, fmi3Boolean)
FTQ_GET(String, 'S', 3, fmi3String)
FTQ_SET(Float64, 'F', 0, fmi3Float64)
FTQ_SET(Int32, 'I', 1, fmi3Int32)
FTQ_SET(Boolean, 'B', 2, fmi3Boolean)
FTQ_SET(String, 'S', 3, fmi3String)

/* Types this FMU has no variable of: only an empty call succeeds. */
#define FTQ_NONE_GET(Type, ValueType)                                                                     \
    FMI3_Export fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                                         ValueType v[], size_t nv)                                        \
    {                                                                                                     \
        (void)v, (void)nv;                                                                                \
        INSTANCE("fmi3Get" #Type, ANY)                                                                    \
        if (n)                                                                                            \
            return refuse(w, fmi3Error, "%s: fmi3Get" #Type ": value reference %u is not a " #Type        \
                                        " variable of this FMU (it has none)", w->name, vr ? vr[0] : 0u); \
        return fmi3OK;                                                                                    \
    }                                                                                                     \
    FMI3_Export fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t n,         \
                                         const ValueType v[], size_t nv)                                  \
    {                                                                                                     \
        (void)v, (void)nv;                                                                                \
        INSTANCE("fmi3Set" #Type, ANY)                                                                    \
        if (n)                                                                                            \
            return refuse(w, fmi3Error, "%s: fmi3Set" #Type ": value reference %u is not a " #Type        \
                                        " variable of this FMU (it has none)", w->name, vr ? vr[0] : 0u); \
        return fmi3OK;                                                                                    \
    }
FTQ_NONE_GET(Float32, fmi3Float32)
FTQ_NONE_GET(Int8, fmi3Int8)
FTQ_NONE_GET(UInt8, fmi3UInt8)
FTQ_NONE_GET(Int16, fmi3Int16)
FTQ_NONE_GET(UInt16, fmi3UInt16)
FTQ_NONE_GET(UInt32, fmi3UInt32)
FTQ_NONE_GET(Int64, fmi3Int64)
FTQ_NONE_GET(UInt64, fmi3UInt64)

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[],
                                     fmi3Binary v[], size_t nv)
{
    (void)sizes, (void)v, (void)nv;
    INSTANCE("fmi3GetBinary", ANY)
    return n ? refuse(w, fmi3Error, "%s: fmi3GetBinary: value reference %u is not a Binary variable of this FMU "
                                    "(it has none)", w->name, vr ? vr[0] : 0u)
             : fmi3OK;
}
FMI3_Export fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                                     const fmi3Binary v[], size_t nv)
{
    (void)sizes, (void)v, (void)nv;
    INSTANCE("fmi3SetBinary", ANY)
    return n ? refuse(w, fmi3Error, "%s: fmi3SetBinary: value reference %u is not a Binary variable of this FMU "
                                    "(it has none)", w->name, vr ? vr[0] : 0u)
             : fmi3OK;
}

FMI3_Export fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
                                  fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                  fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    INSTANCE("fmi3DoStep", BIT(STEPPING))
    char why[512];
    if (!ftq_check_step("fmi3DoStep", t, h, why, sizeof why))
        return refuse(w, fmi3Error, "%s: %s", w->name, why);
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return refuse(w, fmi3Error, "%s: fmi3DoStep: %s is NULL", w->name,
                      !eventHandlingNeeded ? "eventHandlingNeeded"
                      : !terminateSimulation ? "terminateSimulation"
                      : !earlyReturn       ? "earlyReturn"
                                           : "lastSuccessfulTime");
    return track(w, p_fmi3DoStep(w->inner, t, h, noSetPrior, eventHandlingNeeded, terminateSimulation, earlyReturn,
                                 lastSuccessfulTime));
}

/* -- FMU state -------------------------------------------------------------------------------- */

#define STATE(call, s)                                                                                            \
    if (!ftq_has(&states, s))                                                                                     \
        return refuse(w, fmi3Error, "%s: %s: FMUState %p is not a state of this FMU (unknown or freed)", w->name, \
                      call, (void *)(s));

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s)
{
    INSTANCE("fmi3GetFMUState", ANY)
    if (!s)
        return refuse(w, fmi3Error, "%s: fmi3GetFMUState: FMUState is NULL", w->name);
    int reuse = *s && ftq_has(&states, *s); /* a state given back is overwritten */
    fmi3FMUState fresh = NULL;
    fmi3Status status = track(w, p_fmi3GetFMUState(w->inner, &fresh));
    if (status > fmi3Warning || !fresh)
        return status > fmi3Warning ? status : refuse(w, fmi3Error, "%s: fmi3GetFMUState: no state", w->name);
    if (reuse) {
        ftq_remove(&states, *s);
        p_fmi3FreeFMUState(w->inner, s);
    }
    if (!ftq_add_owned(&states, fresh, w, w->phase)) {
        p_fmi3FreeFMUState(w->inner, &fresh);
        return refuse(w, fmi3Error, "%s: fmi3GetFMUState: more than %d FMU states at once", w->name, FTQ_SLOTS);
    }
    *s = fresh;
    return status;
}

FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s)
{
    INSTANCE("fmi3SetFMUState", ANY)
    STATE("fmi3SetFMUState", s)
    int phase = ftq_tag(&states, s);
    unsigned before = atomic_load(&w->errors);
    fmi3Status status = track(w, p_fmi3SetFMUState(w->inner, s));
    if (status <= fmi3Warning && atomic_load(&w->errors) != before) /* the slave refused it (logged) */
        return refuse(w, fmi3Error, "%s: fmi3SetFMUState: the state was not set (the reason is logged above)",
                      w->name);
    if (status <= fmi3Warning && phase >= 0 && w->phase != BROKEN)
        w->phase = phase; /* the instance is where the state was taken: initialised or not */
    return status;
}

FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s)
{
    INSTANCE("fmi3FreeFMUState", ANY | BIT(BROKEN))
    if (!s)
        return refuse(w, fmi3Error, "%s: fmi3FreeFMUState: FMUState is NULL", w->name);
    if (!*s)
        return fmi3OK;
    STATE("fmi3FreeFMUState", *s)
    ftq_remove(&states, *s);
    fmi3Status status = p_fmi3FreeFMUState(w->inner, s);
    *s = NULL; /* FMI: the pointer is NULL afterwards */
    return status;
}

FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size)
{
    INSTANCE("fmi3SerializedFMUStateSize", ANY)
    if (!size)
        return refuse(w, fmi3Error, "%s: fmi3SerializedFMUStateSize: size is NULL", w->name);
    STATE("fmi3SerializedFMUStateSize", s)
    return track(w, p_fmi3SerializedFMUStateSize(w->inner, s, size));
}

FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t size)
{
    INSTANCE("fmi3SerializeFMUState", ANY)
    STATE("fmi3SerializeFMUState", s)
    size_t need = 0;
    fmi3Status status = track(w, p_fmi3SerializedFMUStateSize(w->inner, s, &need));
    if (status > fmi3Warning)
        return status;
    if (!b || size < need)
        return refuse(w, fmi3Error,
                      "%s: fmi3SerializeFMUState: the buffer %s; the state needs %zu bytes (fmi3SerializedFMUStateSize)",
                      w->name, b ? "is too small" : "is NULL", need);
    return track(w, p_fmi3SerializeFMUState(w->inner, s, b, need));
}

FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t size, fmi3FMUState *s)
{
    INSTANCE("fmi3DeserializeFMUState", ANY)
    if (!s)
        return refuse(w, fmi3Error, "%s: fmi3DeserializeFMUState: FMUState is NULL", w->name);
    char why[1024];
    if (!ftq_check_state(b, size, w->in.guid, why, sizeof why))
        return refuse(w, fmi3Error, "%s: fmi3DeserializeFMUState: %s", w->name, why);
    fmi3FMUState fresh = NULL;
    fmi3Status status = track(w, p_fmi3DeserializeFMUState(w->inner, b, size, &fresh));
    if (status > fmi3Warning)
        return status;
    size_t back = 0; /* what the slave could not read serializes to nothing (block.py) */
    if (!fresh || p_fmi3SerializedFMUStateSize(w->inner, fresh, &back) > fmi3Warning || back == 0) {
        if (fresh)
            p_fmi3FreeFMUState(w->inner, &fresh);
        return refuse(w, fmi3Error, "%s: fmi3DeserializeFMUState: the state's payload is not a state of this FMU",
                      w->name);
    }
    if (!ftq_add_owned(&states, fresh, w, ftq_state_phase(b, size))) {
        p_fmi3FreeFMUState(w->inner, &fresh);
        return refuse(w, fmi3Error, "%s: fmi3DeserializeFMUState: more than %d FMU states at once", w->name,
                      FTQ_SLOTS);
    }
    *s = fresh;
    return status;
}

/* -- what this co-simulation FMU offers nothing for -------------------------------------------- */

/* A call this FMU offers nothing for: fmi3Error, saying why. */
static fmi3Status not_provided(fmi3Instance c, const char *call, const char *why)
{
    INSTANCE(call, ANY | BIT(BROKEN))
    return refuse(w, fmi3Error, "%s: %s: not provided by " FTQ_MODEL " (%s)", w->name, call, why);
}

#define CS "a co-simulation FMU only"
#define NO_EVENTS "it has no event mode and no clocks"

FMI3_Export fmi3Status fmi3EnterEventMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterEventMode", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock v[])
{
    (void)vr, (void)n, (void)v;
    return not_provided(c, "fmi3GetClock", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[])
{
    (void)vr, (void)n, (void)v;
    return not_provided(c, "fmi3SetClock", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n)
{
    (void)vr, (void)n;
    return not_provided(c, "fmi3GetNumberOfVariableDependencies", "providesPerElementDependencies is false");
}
FMI3_Export fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference d, size_t e[],
                                                   fmi3ValueReference i[], size_t ei[], fmi3DependencyKind k[],
                                                   size_t n)
{
    (void)d, (void)e, (void)i, (void)ei, (void)k, (void)n;
    return not_provided(c, "fmi3GetVariableDependencies", "providesPerElementDependencies is false");
}
FMI3_Export fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[],
                                                    size_t ns, fmi3Float64 d[], size_t nd)
{
    (void)u, (void)nu, (void)k, (void)nk, (void)s, (void)ns, (void)d, (void)nd;
    return not_provided(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives is false");
}
FMI3_Export fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                                const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[],
                                                size_t ns, fmi3Float64 d[], size_t nd)
{
    (void)u, (void)nu, (void)k, (void)nk, (void)s, (void)ns, (void)d, (void)nd;
    return not_provided(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}
FMI3_Export fmi3Status fmi3EnterConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterConfigurationMode", "it has no structural parameters");
}
FMI3_Export fmi3Status fmi3ExitConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3ExitConfigurationMode", "it has no structural parameters");
}
FMI3_Export fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[],
                                              fmi3IntervalQualifier q[])
{
    (void)vr, (void)n, (void)i, (void)q;
    return not_provided(c, "fmi3GetIntervalDecimal", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c_[],
                                               fmi3UInt64 r[], fmi3IntervalQualifier q[])
{
    (void)vr, (void)n, (void)c_, (void)r, (void)q;
    return not_provided(c, "fmi3GetIntervalFraction", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
{
    (void)vr, (void)n, (void)s;
    return not_provided(c, "fmi3GetShiftDecimal", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c_[],
                                            fmi3UInt64 r[])
{
    (void)vr, (void)n, (void)c_, (void)r;
    return not_provided(c, "fmi3GetShiftFraction", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                              const fmi3Float64 i[])
{
    (void)vr, (void)n, (void)i;
    return not_provided(c, "fmi3SetIntervalDecimal", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                               const fmi3UInt64 c_[], const fmi3UInt64 r[])
{
    (void)vr, (void)n, (void)c_, (void)r;
    return not_provided(c, "fmi3SetIntervalFraction", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                           const fmi3Float64 s[])
{
    (void)vr, (void)n, (void)s;
    return not_provided(c, "fmi3SetShiftDecimal", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                            const fmi3UInt64 c_[], const fmi3UInt64 r[])
{
    (void)vr, (void)n, (void)c_, (void)r;
    return not_provided(c, "fmi3SetShiftFraction", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c)
{
    return not_provided(c, "fmi3EvaluateDiscreteStates", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *c_,
                                                fmi3Boolean *d, fmi3Boolean *e, fmi3Float64 *t)
{
    (void)a, (void)b, (void)c_, (void)d, (void)e, (void)t;
    return not_provided(c, "fmi3UpdateDiscreteStates", NO_EVENTS);
}
FMI3_Export fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterContinuousTimeMode", CS);
}
FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean n, fmi3Boolean *e, fmi3Boolean *t)
{
    (void)n, (void)e, (void)t;
    return not_provided(c, "fmi3CompletedIntegratorStep", CS);
}
FMI3_Export fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t)
{
    (void)t;
    return not_provided(c, "fmi3SetTime", CS);
}
FMI3_Export fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n)
{
    (void)x, (void)n;
    return not_provided(c, "fmi3SetContinuousStates", CS);
}
FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 x[], size_t n)
{
    (void)x, (void)n;
    return not_provided(c, "fmi3GetContinuousStateDerivatives", CS);
}
FMI3_Export fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 x[], size_t n)
{
    (void)x, (void)n;
    return not_provided(c, "fmi3GetEventIndicators", CS);
}
FMI3_Export fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n)
{
    (void)x, (void)n;
    return not_provided(c, "fmi3GetContinuousStates", CS);
}
FMI3_Export fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n)
{
    (void)x, (void)n;
    return not_provided(c, "fmi3GetNominalsOfContinuousStates", CS);
}
FMI3_Export fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{
    (void)n;
    return not_provided(c, "fmi3GetNumberOfEventIndicators", CS);
}
FMI3_Export fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{
    (void)n;
    return not_provided(c, "fmi3GetNumberOfContinuousStates", CS);
}
FMI3_Export fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                                const fmi3Int32 o[], fmi3Float64 v[], size_t nv)
{
    (void)vr, (void)n, (void)o, (void)v, (void)nv;
    return not_provided(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
FMI3_Export fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t)
{
    (void)clock, (void)t;
    return not_provided(c, "fmi3ActivateModelPartition", CS);
}
