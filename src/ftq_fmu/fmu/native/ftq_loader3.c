/*
 * ftq_loader3.c: the FMI 3.0 entry points of an ftq-fmu FMU on Linux (binaries/x86_64-linux/<model>.so).
 *
 * The FMI 3.0 twin of ftq_loader.c: pythonfmu3's binary, like pythonfmu's, is not linked to
 * libpython and loads only in a process that already runs Python.  On the first
 * fmi3InstantiateCoSimulation this loader makes a CPython runtime available (ensure_python in
 * ftq_python.h: the host's own, $FTQ_FMU_LIBPYTHON, the interpreter the FMU carries, or the one
 * recorded at build time), opens the exit fix and pythonfmu3's binary beside it
 * (<model>.pythonfmu.so), and forwards every FMI 3.0 call to it.  A failure is logged through the
 * host's logMessage and fmi3InstantiateCoSimulation returns NULL; the host never crashes.
 *
 * Forwarding: every function but the four answered here (fmi3GetVersion, the three instantiate
 * functions, fmi3FreeInstance) is a two-instruction trampoline, "jmp *pointer", that leaves the
 * caller's arguments in place: one line per function, whatever its signature (x86-64 only, as the
 * binaries/x86_64-linux folder is).  A function is reached only through an instance, and an
 * instance exists only once the pointers are set.
 *
 * Compiled by ftq_fmu.fmu.build with the system C compiler:
 *   cc -shared -fPIC -O2 -I<fmpy>/c-code [-I<python>/include -DFTQ_CARRIED_LIB=...] -DFTQ_MODEL=... -ldl
 */
#define _GNU_SOURCE

#include "fmi3Functions.h"

#define FTQ_SELF_SYMBOL fmi3InstantiateCoSimulation
#include "ftq_python.h"

/* Every FMI 3.0 function pythonfmu3's binary exports but the ones answered here. */
#define FTQ_FORWARDED(X)                                                                                   \
    X(fmi3ActivateModelPartition) X(fmi3CompletedIntegratorStep) X(fmi3DeserializeFMUState) X(fmi3DoStep)      \
    X(fmi3EnterConfigurationMode) X(fmi3EnterContinuousTimeMode) X(fmi3EnterEventMode)                         \
    X(fmi3EnterInitializationMode) X(fmi3EnterStepMode) X(fmi3EvaluateDiscreteStates)                          \
    X(fmi3ExitConfigurationMode) X(fmi3ExitInitializationMode) X(fmi3FreeFMUState) X(fmi3GetAdjointDerivative) \
    X(fmi3GetBinary) X(fmi3GetBoolean) X(fmi3GetClock) X(fmi3GetContinuousStateDerivatives)                    \
    X(fmi3GetContinuousStates) X(fmi3GetDirectionalDerivative) X(fmi3GetEventIndicators) X(fmi3GetFMUState)    \
    X(fmi3GetFloat32) X(fmi3GetFloat64) X(fmi3GetInt16) X(fmi3GetInt32) X(fmi3GetInt64) X(fmi3GetInt8)         \
    X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) X(fmi3GetNominalsOfContinuousStates)                  \
    X(fmi3GetNumberOfContinuousStates) X(fmi3GetNumberOfEventIndicators) X(fmi3GetNumberOfVariableDependencies) \
    X(fmi3GetOutputDerivatives) X(fmi3GetShiftDecimal) X(fmi3GetShiftFraction) X(fmi3GetString)               \
    X(fmi3GetUInt16) X(fmi3GetUInt32) X(fmi3GetUInt64) X(fmi3GetUInt8) X(fmi3GetVariableDependencies)          \
    X(fmi3Reset) X(fmi3SerializeFMUState) X(fmi3SerializedFMUStateSize) X(fmi3SetBinary) X(fmi3SetBoolean)     \
    X(fmi3SetClock) X(fmi3SetContinuousStates) X(fmi3SetDebugLogging) X(fmi3SetFMUState) X(fmi3SetFloat32)     \
    X(fmi3SetFloat64) X(fmi3SetInt16) X(fmi3SetInt32) X(fmi3SetInt64) X(fmi3SetInt8) X(fmi3SetIntervalDecimal) \
    X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) X(fmi3SetString) X(fmi3SetTime)  \
    X(fmi3SetUInt16) X(fmi3SetUInt32) X(fmi3SetUInt64) X(fmi3SetUInt8) X(fmi3Terminate)                       \
    X(fmi3UpdateDiscreteStates)

#define FTQ_POINTER(name) __attribute__((visibility("hidden"))) void *ftq_p_##name;
FTQ_FORWARDED(FTQ_POINTER)

#define FTQ_TRAMPOLINE(name)                                                                                 \
    __asm__(".text\n.globl " #name "\n.type " #name ", @function\n" #name ":\n\tjmp *ftq_p_" #name "(%rip)\n" \
            ".size " #name ", .-" #name "\n");
FTQ_FORWARDED(FTQ_TRAMPOLINE)

static fmi3InstantiateCoSimulationTYPE *p_instantiate;
static fmi3FreeInstanceTYPE *p_free;

static void say(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, fmi3Status status, const char *category,
                const char *message)
{
    if (log)
        log(env, status, category, message);
    else
        fprintf(stderr, "%s: %s\n", FTQ_MODEL, message);
}

static int load_pythonfmu3(char *message, size_t size)
{
    void *lib = open_pythonfmu(message, size);
    if (!lib)
        return 0;
#define FTQ_RESOLVE(name)                                                                               \
    if (!(ftq_p_##name = dlsym(lib, #name))) {                                                          \
        snprintf(message, size, FTQ_MODEL ": " FTQ_MODEL ".pythonfmu.so does not export " #name);       \
        return 0;                                                                                       \
    }
    FTQ_FORWARDED(FTQ_RESOLVE)
    p_instantiate = (fmi3InstantiateCoSimulationTYPE *)dlsym(lib, "fmi3InstantiateCoSimulation");
    p_free = (fmi3FreeInstanceTYPE *)dlsym(lib, "fmi3FreeInstance");
    if (!p_instantiate || !p_free) {
        snprintf(message, size, FTQ_MODEL ": " FTQ_MODEL ".pythonfmu.so does not export fmi3InstantiateCoSimulation");
        return 0;
    }
    return 1;
}

/* A logMessage that keeps the last error message instead of printing it (env: char[8192]). */
static void capture(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)category;
    if (status >= fmi3Warning && message)
        snprintf((char *)env, 8192, "%s", message);
}

/* ``start_once``'s report of the runtime it started: logged where the host asked for logging. */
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

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate)
{
    char message[8192] = "";
    struct start_log log = {logMessage, instanceEnvironment, loggingOn};
    if (!start_once(load_pythonfmu3, log_start, &log, message, sizeof message)) {
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError", message);
        return NULL;
    }
    fmi3Instance c = p_instantiate(instanceName, instantiationToken, resourcePath, visible, loggingOn,
                                   eventModeUsed, earlyReturnAllowed, requiredIntermediateVariables,
                                   nRequiredIntermediateVariables, instanceEnvironment, logMessage,
                                   intermediateUpdate);
    if (!c && !loggingOn) {
        /* the slave logs why (a Python exception) only with logging on: ask again with a logger
           that keeps the message, and pass that on as an error.  A second try that succeeds is undone. */
        static char why[8192];
        why[0] = 0;
        fmi3Instance again = p_instantiate(instanceName, instantiationToken, resourcePath, visible, fmi3True,
                                           eventModeUsed, earlyReturnAllowed, requiredIntermediateVariables,
                                           nRequiredIntermediateVariables, why, capture, intermediateUpdate);
        if (again)
            p_free(again);
        if (why[0])
            say(logMessage, instanceEnvironment, fmi3Error, "logStatusError", why);
    }
    if (!c)
        say(logMessage, instanceEnvironment, fmi3Error, "logStatusError",
            FTQ_MODEL ": the Python slave could not be instantiated (its error is logged above)");
    return c;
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
    if (c && loaded)
        p_free(c);
}
