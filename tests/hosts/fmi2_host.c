/*
 * A minimal FMI 2.0 Co-Simulation host in C, for the tests: no libpython linked, no LD_PRELOAD.
 *
 *   fmi2_host (<unzipped FMU dir> <modelIdentifier> <guid> <step> <stop> <vr,vr,...>)...
 *
 * For each FMU (up to 16; the same FMU twice is two instances) dlopens
 * <dir>/binaries/linux64/<modelIdentifier>.so (RTLD_LOCAL, as FMI hosts do) and runs instantiate,
 * setupExperiment, enter/exitInitializationMode; then steps them all together with the first FMU's
 * step to its stop, and terminates and frees them.  It prints a CSV: time, then the given Real
 * variables of each FMU in turn, with 17 digits.
 *
 * FMU state, of the first FMU (fmi2GetFMUstate and the serialization functions):
 *   FMI2_HOST_SAVE=<k>:<file>    at step k, serialize the state into <file> (and run on);
 *   FMI2_HOST_RESUME=<k>:<file>  after initialisation, deserialize <file>, set that state and run
 *                                from step k (the rows before k are not printed).
 * Exit codes: 0 ok, 2 usage, 3 load failure, 4 instantiate returned NULL, 5 a call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "?", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name)                                                                                 \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                                            \
    if (!name) {                                                                                   \
        fprintf(stderr, "missing symbol %s\n", #name);                                            \
        return 3;                                                                                  \
    }
#define CHECK(call)                                                                                \
    if ((call) > fmi2Warning) {                                                                    \
        fprintf(stderr, "%s failed\n", #call);                                                     \
        return 5;                                                                                  \
    }

#define MAX_FMUS 16

int main(int argc, char **argv)
{
    if (argc < 7 || (argc - 1) % 6 != 0 || (argc - 1) / 6 > MAX_FMUS) {
        fprintf(stderr, "usage: %s (<fmu dir> <modelIdentifier> <guid> <step> <stop> <vr,vr,...>)...\n", argv[0]);
        return 2;
    }
    int count = (argc - 1) / 6;
    double step = atof(argv[4]), stop = atof(argv[5]); /* the first FMU's: every FMU steps with it */
    fmi2Component c[MAX_FMUS];
    fmi2DoStepTYPE *doStep[MAX_FMUS];
    fmi2GetRealTYPE *getReal[MAX_FMUS];
    fmi2TerminateTYPE *terminate[MAX_FMUS];
    fmi2FreeInstanceTYPE *freeInstance[MAX_FMUS];
    fmi2ValueReference vrs[MAX_FMUS][512];
    size_t n[MAX_FMUS];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2GetFMUstateTYPE *getState = NULL;
    fmi2SetFMUstateTYPE *setState = NULL;
    fmi2FreeFMUstateTYPE *freeState = NULL;
    fmi2SerializedFMUstateSizeTYPE *stateSize = NULL;
    fmi2SerializeFMUstateTYPE *serialize = NULL;
    fmi2DeSerializeFMUstateTYPE *deserialize = NULL;
    for (int f = 0; f < count; ++f) { /* load and instantiate all, then step all: one process */
        char **a = argv + 1 + 6 * f;
        const char *dir = a[0], *model = a[1], *guid = a[2];
        n[f] = 0;
        for (char *tok = strtok(a[5], ","); tok && n[f] < 512; tok = strtok(NULL, ","))
            vrs[f][n[f]++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
        char path[4096], resources[4200], name[32];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
        snprintf(resources, sizeof resources, "file://%s/resources", dir);
        snprintf(name, sizeof name, "host%d", f);
        void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib) {
            fprintf(stderr, "Failed to load shared library %s: %s\n", path, dlerror());
            return 3;
        }
        LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2Terminate)
        LOAD(fmi2FreeInstance)
        if (f == 0) {
            LOAD(fmi2GetFMUstate) LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate) LOAD(fmi2SerializedFMUstateSize)
            LOAD(fmi2SerializeFMUstate) LOAD(fmi2DeSerializeFMUstate)
            getState = fmi2GetFMUstate;
            setState = fmi2SetFMUstate;
            freeState = fmi2FreeFMUstate;
            stateSize = fmi2SerializedFMUstateSize;
            serialize = fmi2SerializeFMUstate;
            deserialize = fmi2DeSerializeFMUstate;
        }
        doStep[f] = fmi2DoStep;
        getReal[f] = fmi2GetReal;
        terminate[f] = fmi2Terminate;
        freeInstance[f] = fmi2FreeInstance;
        c[f] = fmi2Instantiate(name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
        if (!c[f]) {
            fprintf(stderr, "fmi2Instantiate returned NULL\n");
            return 4;
        }
        CHECK(fmi2SetupExperiment(c[f], fmi2False, 0.0, 0.0, fmi2True, stop))
        CHECK(fmi2EnterInitializationMode(c[f]))
        CHECK(fmi2ExitInitializationMode(c[f]))
    }
    long save_at = -1, k0 = 0;
    char save_file[4096] = "", resume_file[4096] = "";
    if (getenv("FMI2_HOST_SAVE"))
        sscanf(getenv("FMI2_HOST_SAVE"), "%ld:%4095s", &save_at, save_file);
    if (getenv("FMI2_HOST_RESUME") && sscanf(getenv("FMI2_HOST_RESUME"), "%ld:%4095s", &k0, resume_file) == 2) {
        FILE *in = fopen(resume_file, "rb");
        static char bytes[1 << 24];
        size_t size = in ? fread(bytes, 1, sizeof bytes, in) : 0;
        if (in)
            fclose(in);
        fmi2FMUstate state = NULL;
        CHECK(deserialize(c[0], bytes, size, &state))
        CHECK(setState(c[0], state))
        CHECK(freeState(c[0], &state))
    }
    fmi2Real values[512];
    long steps = (long)(stop / step + 0.5);
    for (long k = k0;; ++k) {
        double t = k * step;
        if (k == save_at) {
            fmi2FMUstate state = NULL;
            size_t size = 0;
            CHECK(getState(c[0], &state))
            CHECK(stateSize(c[0], state, &size))
            char *bytes = malloc(size);
            CHECK(serialize(c[0], state, bytes, size))
            FILE *out = fopen(save_file, "wb");
            if (!out || fwrite(bytes, 1, size, out) != size) {
                fprintf(stderr, "cannot write %s\n", save_file);
                return 5;
            }
            fclose(out);
            free(bytes);
            CHECK(freeState(c[0], &state))
        }
        printf("%.17g", t);
        for (int f = 0; f < count; ++f) {
            CHECK(getReal[f](c[f], vrs[f], n[f], values))
            for (size_t i = 0; i < n[f]; ++i)
                printf(",%.17g", values[i]);
        }
        printf("\n");
        if (k == steps)
            break;
        /* the step to the next point t_{k+1} = (k + 1) step, computed as fmpy does */
        for (int f = 0; f < count; ++f)
            CHECK(doStep[f](c[f], t, (k + 1) * step - t, fmi2True))
    }
    for (int f = 0; f < count; ++f) {
        CHECK(terminate[f](c[f]))
        freeInstance[f](c[f]);
    }
    return 0;
}
