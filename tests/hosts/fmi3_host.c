/*
 * A minimal FMI 3.0 Co-Simulation host in C, for the tests: no libpython linked, no LD_PRELOAD.
 *
 *   fmi3_host (<unzipped FMU dir> <modelIdentifier> <instantiationToken> <step> <stop> <vr,vr,...>)...
 *
 * For each FMU (up to 16; the same FMU twice is two instances) dlopens
 * <dir>/binaries/x86_64-linux/<modelIdentifier>.so (RTLD_LOCAL) and runs
 * fmi3InstantiateCoSimulation (no event mode, no early return), enter/exitInitializationMode; then
 * steps them all together with the first FMU's step from t_k = k * step to t_{k+1} up to its stop
 * (as fmi2_host.c), and terminates and frees them.  It prints a CSV: time, then the given Float64
 * variables (one value each) of each FMU in turn, with 17 digits.
 *
 * FMU state, of the first FMU (fmi3GetFMUState and the serialization functions):
 *   FMI3_HOST_SAVE=<k>:<file>    at step k, serialize the state into <file> (and run on);
 *   FMI3_HOST_RESUME=<k>:<file>  after initialisation, deserialize <file>, set that state and run
 *                                from step k (the rows before k are not printed).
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

#define MAX_FMUS 16

typedef struct {
    fmi3Instance c;
    fmi3DoStepTYPE *doStep;
    fmi3GetFloat64TYPE *getFloat64;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *freeInstance;
    fmi3GetFMUStateTYPE *getState;
    fmi3SetFMUStateTYPE *setState;
    fmi3FreeFMUStateTYPE *freeState;
    fmi3SerializedFMUStateSizeTYPE *stateSize;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
    fmi3ValueReference vrs[512];
    size_t n;
} Fmu;

/* load, instantiate and initialise one FMU from its six arguments */
static int start(Fmu *f, char **a, double stop)
{
    f->n = 0;
    for (char *tok = strtok(a[5], ","); tok && f->n < 512; tok = strtok(NULL, ","))
        f->vrs[f->n++] = (fmi3ValueReference)strtoul(tok, NULL, 10);
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", a[0], a[1]);
    snprintf(resources, sizeof resources, "%s/resources/", a[0]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3GetFloat64) LOAD(fmi3DoStep) LOAD(fmi3Terminate) LOAD(fmi3FreeInstance)
    LOAD(fmi3GetFMUState) LOAD(fmi3SetFMUState) LOAD(fmi3FreeFMUState) LOAD(fmi3SerializedFMUStateSize)
    LOAD(fmi3SerializeFMUState) LOAD(fmi3DeserializeFMUState)
    f->doStep = fmi3DoStep;
    f->getFloat64 = fmi3GetFloat64;
    f->terminate = fmi3Terminate;
    f->freeInstance = fmi3FreeInstance;
    f->getState = fmi3GetFMUState;
    f->setState = fmi3SetFMUState;
    f->freeState = fmi3FreeFMUState;
    f->stateSize = fmi3SerializedFMUStateSize;
    f->serialize = fmi3SerializeFMUState;
    f->deserialize = fmi3DeserializeFMUState;
    f->c = fmi3InstantiateCoSimulation(a[1], a[2], resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                       NULL, logger, NULL);
    if (!f->c) {
        fprintf(stderr, "fmi3InstantiateCoSimulation returned NULL\n");
        return 4;
    }
    CHECK(fmi3EnterInitializationMode(f->c, fmi3False, 0.0, 0.0, fmi3True, stop))
    CHECK(fmi3ExitInitializationMode(f->c))
    return 0;
}

static int save(Fmu *f, const char *file)
{
    fmi3FMUState state = NULL;
    size_t size = 0;
    CHECK(f->getState(f->c, &state))
    CHECK(f->stateSize(f->c, state, &size))
    fmi3Byte *bytes = malloc(size);
    CHECK(f->serialize(f->c, state, bytes, size))
    FILE *out = fopen(file, "wb");
    if (!out || fwrite(bytes, 1, size, out) != size) {
        fprintf(stderr, "cannot write %s\n", file);
        return 5;
    }
    fclose(out);
    free(bytes);
    CHECK(f->freeState(f->c, &state))
    return 0;
}

static int resume(Fmu *f, const char *file)
{
    static fmi3Byte bytes[1 << 24];
    FILE *in = fopen(file, "rb");
    size_t size = in ? fread(bytes, 1, sizeof bytes, in) : 0;
    if (in)
        fclose(in);
    fmi3FMUState state = NULL;
    CHECK(f->deserialize(f->c, bytes, size, &state))
    CHECK(f->setState(f->c, state))
    CHECK(f->freeState(f->c, &state))
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 7 || (argc - 1) % 6 != 0 || (argc - 1) / 6 > MAX_FMUS) {
        fprintf(stderr, "usage: %s (<fmu dir> <modelIdentifier> <token> <step> <stop> <vr,vr,...>)...\n", argv[0]);
        return 2;
    }
    int count = (argc - 1) / 6, rc;
    double step = atof(argv[4]), stop = atof(argv[5]); /* the first FMU's: every FMU steps with it */
    static Fmu fmus[MAX_FMUS];
    for (int f = 0; f < count; ++f) /* load and instantiate all, then step all: one process */
        if ((rc = start(&fmus[f], argv + 1 + 6 * f, stop)) != 0)
            return rc;
    long save_at = -1, k0 = 0;
    char save_file[4096] = "", resume_file[4096] = "";
    if (getenv("FMI3_HOST_SAVE"))
        sscanf(getenv("FMI3_HOST_SAVE"), "%ld:%4095s", &save_at, save_file);
    if (getenv("FMI3_HOST_RESUME") && sscanf(getenv("FMI3_HOST_RESUME"), "%ld:%4095s", &k0, resume_file) == 2)
        if ((rc = resume(&fmus[0], resume_file)) != 0)
            return rc;
    long steps = (long)(stop / step + 0.5);
    double values[512];
    for (long k = k0;; ++k) {
        double t = k * step;
        if (k == save_at && (rc = save(&fmus[0], save_file)) != 0)
            return rc;
        printf("%.17g", t);
        for (int f = 0; f < count; ++f) {
            CHECK(fmus[f].getFloat64(fmus[f].c, fmus[f].vrs, fmus[f].n, values, fmus[f].n))
            for (size_t i = 0; i < fmus[f].n; ++i)
                printf(",%.17g", values[i]);
        }
        printf("\n");
        if (k == steps)
            break;
        /* the step to the next point t_{k+1} = (k + 1) step, computed as fmpy (and fmi2_host) do */
        int ended = 0;
        for (int f = 0; f < count; ++f) {
            fmi3Boolean event, terminate = fmi3False, early;
            fmi3Float64 reached;
            CHECK(fmus[f].doStep(fmus[f].c, t, (k + 1) * step - t, fmi3True, &event, &terminate, &early, &reached))
            ended |= terminate;
        }
        if (ended)
            break;
    }
    for (int f = 0; f < count; ++f) {
        CHECK(fmus[f].terminate(fmus[f].c))
        fmus[f].freeInstance(fmus[f].c);
    }
    return 0;
}
