/*
 * A minimal FMI 3.0 Co-Simulation host in C, for the tests: no libpython linked, no LD_PRELOAD.
 *
 *   fmi3_host <unzipped FMU dir> <modelIdentifier> <instantiationToken> <step> <stop> <vr,vr,...>
 *
 * dlopens <dir>/binaries/x86_64-linux/<modelIdentifier>.so (RTLD_LOCAL), runs
 * fmi3InstantiateCoSimulation (no event mode, no early return), enter/exitInitializationMode,
 * then fmi3DoStep from t_k = k * step to t_{k+1} up to stop (as fmi2_host.c), and terminates and frees the instance.  It prints
 * a CSV: time, then the given Float64 variables (one value each), with 17 digits.
 * Exit codes: 0 ok, 2 usage, 3 load failure, 4 instantiate returned NULL, 5 a call failed.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "status %d %s: %s\n", (int)status, category ? category : "", message ? message : "");
}

#define LOAD(name)                                                                                 \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                                            \
    if (!name) {                                                                                   \
        fprintf(stderr, "missing symbol %s\n", #name);                                            \
        return 3;                                                                                  \
    }
#define CHECK(call)                                                                                \
    if ((call) > fmi3Warning) {                                                                    \
        fprintf(stderr, "%s failed\n", #call);                                                     \
        return 5;                                                                                  \
    }

int main(int argc, char **argv)
{
    if (argc != 7) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <token> <step> <stop> <vr,vr,...>\n", argv[0]);
        return 2;
    }
    double step = atof(argv[4]), stop = atof(argv[5]);
    fmi3ValueReference vrs[256];
    size_t n = 0;
    for (char *tok = strtok(argv[6], ","); tok && n < 256; tok = strtok(NULL, ","))
        vrs[n++] = (fmi3ValueReference)strtoul(tok, NULL, 10);
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "%s/resources/", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    LOAD(fmi3InstantiateCoSimulation)
    LOAD(fmi3EnterInitializationMode)
    LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3GetFloat64)
    LOAD(fmi3DoStep)
    LOAD(fmi3Terminate)
    LOAD(fmi3FreeInstance)
    fmi3Instance c = fmi3InstantiateCoSimulation(argv[2], argv[3], resources, fmi3False, fmi3False, fmi3False,
                                                 fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c)
        return 4;
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, stop))
    CHECK(fmi3ExitInitializationMode(c))
    long steps = (long)(stop / step + 0.5);
    double values[256];
    for (long k = 0;; ++k) {
        double t = k * step;
        CHECK(fmi3GetFloat64(c, vrs, n, values, n))
        printf("%.17g", t);
        for (size_t i = 0; i < n; ++i)
            printf(",%.17g", values[i]);
        printf("\n");
        if (k == steps)
            break;
        fmi3Boolean event, terminate, early;
        fmi3Float64 reached;
        /* the step to the next point t_{k+1} = (k + 1) step, computed as fmpy (and fmi2_host) do */
        CHECK(fmi3DoStep(c, t, (k + 1) * step - t, fmi3True, &event, &terminate, &early, &reached))
        if (terminate)
            break;
    }
    CHECK(fmi3Terminate(c))
    fmi3FreeInstance(c);
    return 0;
}
