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
 * It then dlopens libftq_exitfix.so (RTLD_GLOBAL: a fix for pythonfmu's exit-time use-after-free,
 * see ftq_exitfix.c) and the pythonfmu binary next to it (<model>.pythonfmu.so), and forwards every
 * FMI call to it.  If no runtime can be started, fmi2Instantiate logs what is missing and how to
 * fix it, and returns NULL; it never crashes the host.  No Python symbol is linked: the PyConfig
 * types come from the carried version's headers, the functions from dlsym.
 *
 * Compiled by ftq_fmu.fmu.build with the system C compiler:
 *   cc -shared -fPIC -O2 -I<fmpy>/c-code [-I<python>/include -DFTQ_CARRIED_LIB=...] -DFTQ_MODEL=... -ldl
 */
#define _GNU_SOURCE

#include "fmi2Functions.h"

#define FTQ_SELF_SYMBOL fmi2Instantiate
#include "ftq_python.h" /* the Python start, shared with ftq_loader3.c */

/* Every FMI 2.0 Co-Simulation function that the pythonfmu binary exports, besides the three
   answered here (fmi2GetTypesPlatform, fmi2GetVersion, fmi2Instantiate). */
#define FTQ_FORWARDED(X)                                                                           \
    X(fmi2SetDebugLogging) X(fmi2FreeInstance) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger)    \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean)           \
    X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate)                      \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)               \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives)  \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)   \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define FTQ_POINTER(name) static name##TYPE *p_##name;
FTQ_FORWARDED(FTQ_POINTER)
static fmi2InstantiateTYPE *p_fmi2Instantiate;


static void say(const fmi2CallbackFunctions *f, fmi2String instance, fmi2Status status, const char *category,
                const char *message)
{
    if (f && f->logger)
        f->logger(f->componentEnvironment, instance ? instance : FTQ_MODEL, status, category, "%s", message);
    else
        fprintf(stderr, "%s: %s\n", instance ? instance : FTQ_MODEL, message);
}

/* Open the pythonfmu binary and resolve its entry points. */
static int load_pythonfmu(char *message, size_t size)
{
    void *lib = open_pythonfmu(message, size);
    if (!lib)
        return 0;
    const char *path = FTQ_MODEL ".pythonfmu.so";
#define FTQ_RESOLVE(name)                                                                        \
    if (!(p_##name = (name##TYPE *)dlsym(lib, #name))) {                                         \
        snprintf(message, size, FTQ_MODEL ": %s does not export " #name, path);                  \
        return 0;                                                                                \
    }
    FTQ_FORWARDED(FTQ_RESOLVE)
    FTQ_RESOLVE(fmi2Instantiate)
    return 1;
}

/* A logger that keeps the last error message (in struct captured) instead of printing it. */
struct captured {
    char text[8192];
};

static void capture(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                    fmi2String message, ...)
{
    (void)instance;
    (void)category;
    if (status < fmi2Warning || !message)
        return;
    struct captured *c = (struct captured *)env;
    va_list args;
    va_start(args, message);
    vsnprintf(c->text, sizeof c->text, message, args);
    va_end(args);
}

/* ``start_once``'s report of the runtime it started: logged where the host asked for logging. */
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

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char message[8192] = "";
    struct start_log log = {functions, instanceName, loggingOn};
    if (!start_once(load_pythonfmu, log_start, &log, message, sizeof message)) {
        say(functions, instanceName, fmi2Error, "logError", message);
        return NULL;
    }
    fmi2Component c = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible,
                                        loggingOn);
    if (!c && !loggingOn) {
        /* pythonfmu logs why (a Python exception) only with logging on: ask again, with a logger that
           keeps the message, and pass that on as an error.  A second try that succeeds is undone. */
        struct captured why = {""};
        fmi2CallbackFunctions keep = *functions;
        keep.logger = capture;
        keep.componentEnvironment = &why;
        fmi2Component again = p_fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &keep, visible,
                                                fmi2True);
        if (again)
            p_fmi2FreeInstance(again); /* it holds &keep, which is about to go */
        if (why.text[0])
            say(functions, instanceName, fmi2Error, "logError", why.text);
    }
    if (!c)
        say(functions, instanceName, fmi2Error, "logError",
            FTQ_MODEL ": the Python slave could not be instantiated (its error is logged above)");
    return c;
}

/* Forwarders: a component exists only if fmi2Instantiate succeeded, so the pointers are set. */
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{ return p_fmi2SetDebugLogging(c, on, n, cat); }
FMI2_Export void fmi2FreeInstance(fmi2Component c)
{ if (c && loaded) p_fmi2FreeInstance(c); }
FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                                           fmi2Boolean stopDef, fmi2Real t1)
{ return p_fmi2SetupExperiment(c, tolDef, tol, t0, stopDef, t1); }
FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return p_fmi2EnterInitializationMode(c); }
FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return p_fmi2ExitInitializationMode(c); }
FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) { return p_fmi2Terminate(c); }
FMI2_Export fmi2Status fmi2Reset(fmi2Component c) { return p_fmi2Reset(c); }
FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ return p_fmi2GetReal(c, vr, n, v); }
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ return p_fmi2GetInteger(c, vr, n, v); }
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ return p_fmi2GetBoolean(c, vr, n, v); }
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ return p_fmi2GetString(c, vr, n, v); }
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[])
{ return p_fmi2SetReal(c, vr, n, v); }
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer v[])
{ return p_fmi2SetInteger(c, vr, n, v); }
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean v[])
{ return p_fmi2SetBoolean(c, vr, n, v); }
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ return p_fmi2SetString(c, vr, n, v); }
FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return p_fmi2GetFMUstate(c, s); }
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return p_fmi2SetFMUstate(c, s); }
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return p_fmi2FreeFMUstate(c, s); }
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{ return p_fmi2SerializedFMUstateSize(c, s, size); }
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{ return p_fmi2SerializeFMUstate(c, s, b, size); }
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s)
{ return p_fmi2DeSerializeFMUstate(c, b, size, s); }
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                                    fmi2Real dz[])
{ return p_fmi2GetDirectionalDerivative(c, u, nu, z, nz, dv, dz); }
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real v[])
{ return p_fmi2SetRealInputDerivatives(c, vr, n, order, v); }
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real v[])
{ return p_fmi2GetRealOutputDerivatives(c, vr, n, order, v); }
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{ return p_fmi2DoStep(c, t, h, noSetPrior); }
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { return p_fmi2CancelStep(c); }
FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{ return p_fmi2GetStatus(c, k, v); }
FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{ return p_fmi2GetRealStatus(c, k, v); }
FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{ return p_fmi2GetIntegerStatus(c, k, v); }
FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{ return p_fmi2GetBooleanStatus(c, k, v); }
FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{ return p_fmi2GetStringStatus(c, k, v); }
