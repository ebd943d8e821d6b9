/*
 * A minimal FMI 2.0 Co-Simulation host in C, for the tests: no libpython linked, no LD_PRELOAD.
 *
 *   fmi2_host <unzipped FMU dir> <modelIdentifier> <guid> <step> <stop> <vr,vr,...>
 *
 * dlopens <dir>/binaries/linux64/<modelIdentifier>.so (RTLD_LOCAL, as FMI hosts do), runs
 * instantiate, setupExperiment, enter/exitInitializationMode, doStep to <stop>, terminate and
 * freeInstance, and prints a CSV of the given Real variables (time first) with 17 digits.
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

int main(int argc, char **argv)
{
    if (argc != 7) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <step> <stop> <vr,vr,...>\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    double step = atof(argv[4]), stop = atof(argv[5]);
    fmi2ValueReference vrs[512];
    size_t n = 0;
    for (char *tok = strtok(argv[6], ","); tok && n < 512; tok = strtok(NULL, ","))
        vrs[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);

    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "Failed to load shared library %s: %s\n", path, dlerror());
        return 3;
    }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate returned NULL\n");
        return 4;
    }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, stop))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2ExitInitializationMode(c))
    fmi2Real values[512];
    long steps = (long)(stop / step + 0.5);
    for (long k = 0;; ++k) {
        double t = k * step;
        CHECK(fmi2GetReal(c, vrs, n, values))
        printf("%.17g", t);
        for (size_t i = 0; i < n; ++i)
            printf(",%.17g", values[i]);
        printf("\n");
        if (k == steps)
            break;
        /* the step to the next point t_{k+1} = (k + 1) step, computed as fmpy does */
        CHECK(fmi2DoStep(c, t, (k + 1) * step - t, fmi2True))
    }
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    return 0;
}
