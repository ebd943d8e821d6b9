/*
 * An FMI 2.0 host in C that instantiates and frees one FMU again and again, for the memory test
 * (tests/test_fmu_contents.py): no libpython linked, the FMU's library loaded once (as a tool that
 * runs many simulations in one process does).
 *
 *   fmi2_cycles_host <unzipped FMU dir> <modelIdentifier> <guid> <cycles>
 *
 * Each cycle: instantiate, setupExperiment, enter/exitInitializationMode, one doStep of 1 ms,
 * terminate, free.  After every 100 cycles it prints "<cycles> <resident set in kB>".
 * Exit codes: 0 ok, 2 usage, 3 load failure, 4 instantiate returned NULL, 5 a call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    (void)category;
    if (status <= fmi2Warning)
        return;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d: ", name ? name : "?", (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

static long resident_kb(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) {
        if (fscanf(f, "%ld %ld", &pages, &resident) != 2)
            resident = 0;
        fclose(f);
    }
    return resident * 4;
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
    if (argc != 5) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <cycles>\n", argv[0]);
        return 2;
    }
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 3;
    }
    LOAD(fmi2Instantiate)
    LOAD(fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2DoStep)
    LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)
    fmi2CallbackFunctions functions = {logger, calloc, free, NULL, NULL};
    int cycles = atoi(argv[4]);
    for (int k = 1; k <= cycles; ++k) {
        fmi2Component c = fmi2Instantiate("cycle", fmi2CoSimulation, argv[3], uri, &functions, fmi2False, fmi2False);
        if (!c)
            return 4;
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
        CHECK(fmi2EnterInitializationMode(c))
        CHECK(fmi2ExitInitializationMode(c))
        CHECK(fmi2DoStep(c, 0.0, 1e-3, fmi2True))
        CHECK(fmi2Terminate(c))
        fmi2FreeInstance(c);
        if (k % 100 == 0)
            printf("%d %ld\n", k, resident_kb());
    }
    return 0;
}
