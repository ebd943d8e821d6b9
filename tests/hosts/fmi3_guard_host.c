/*
 * A hostile FMI 3.0 Co-Simulation host in C, for tests/test_fmu_guard.py: the FMI 3.0 twin of
 * fmi2_guard_host.c (the same cases, lines and exit codes; read that file's header).  Differences:
 *   - dlopens <dir>/binaries/x86_64-linux/<modelIdentifier>.so and instantiates with
 *     fmi3InstantiateCoSimulation (no event mode, no early return), resourcePath <dir>/resources/
 *     (a native path with its trailing slash), the instance's name as its instanceEnvironment;
 *   - a run: fmi3EnterInitializationMode (t0 = 0, no stop time), fmi3ExitInitializationMode, then
 *     fmi3DoStep from t_k = k h to t_{k+1} (h = 1e-3), the inputs set with fmi3SetFloat64 before;
 *   - resource <steps> <path>...: each path is a resourcePath (@NULL: a NULL pointer);
 *   - instantiate <variant>: null_name wrong_token null_token model_exchange ok terminate_then_free;
 *   - call rows: those of FMI 2.0 in FMI 3.0 (fmi3SetFloat64/GetFloat64, fmi3SetInt32 on a
 *     Float64, fmi3DoStep, fmi3SerializeFMUState ...), and nvalues_short (fmi3GetFloat64 with
 *     nValues < nValueReferences);
 *   - string, cycles, phase_state: those of FMI 2.0 in FMI 3.0 (no setupExperiment);
 *   - nvalues <probe> <array vr> <its number of values>: FMI 3.0 only, fmi3Get/SetFloat64 with the
 *     right nValues and with SIZE_MAX on an array parameter, an output, an input (run_nvalues);
 *     "values <label> <hex>,..." lines: the array's values;
 *   - null <before|after> <function>: every FMI 3.0 function;
 *   - outputs: the bits of each fmi3Float64.
 * Log messages go to stderr: "log [<instanceEnvironment>] status <n> <category>: <message>".
 * GUARD_LOGGING=1: loggingOn; GUARD_SETLOCALE=<locale>: setlocale(LC_ALL, <locale>) first.
 * Compiled with -DGUARD_LIBRARY -shared -fPIC: a library exporting guard_main(argc, argv).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <locale.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define FMI3_FUNCTIONS(X)                                                                                     \
    X(fmi3InstantiateCoSimulation) X(fmi3InstantiateModelExchange) X(fmi3FreeInstance) X(fmi3SetDebugLogging) \
    X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) X(fmi3EnterEventMode) X(fmi3Terminate)       \
    X(fmi3Reset) X(fmi3GetFloat32) X(fmi3GetFloat64) X(fmi3GetInt8) X(fmi3GetUInt8) X(fmi3GetInt16)            \
    X(fmi3GetUInt16) X(fmi3GetInt32) X(fmi3GetUInt32) X(fmi3GetInt64) X(fmi3GetUInt64) X(fmi3GetBoolean)       \
    X(fmi3GetString) X(fmi3GetBinary) X(fmi3GetClock) X(fmi3SetFloat32) X(fmi3SetFloat64) X(fmi3SetInt8)       \
    X(fmi3SetUInt8) X(fmi3SetInt16) X(fmi3SetUInt16) X(fmi3SetInt32) X(fmi3SetUInt32) X(fmi3SetInt64)          \
    X(fmi3SetUInt64) X(fmi3SetBoolean) X(fmi3SetString) X(fmi3SetBinary) X(fmi3SetClock)                       \
    X(fmi3GetNumberOfVariableDependencies) X(fmi3GetVariableDependencies) X(fmi3GetFMUState)                   \
    X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize) X(fmi3SerializeFMUState)             \
    X(fmi3DeserializeFMUState) X(fmi3GetDirectionalDerivative) X(fmi3GetAdjointDerivative)                     \
    X(fmi3EnterConfigurationMode) X(fmi3ExitConfigurationMode) X(fmi3GetIntervalDecimal)                       \
    X(fmi3GetIntervalFraction) X(fmi3GetShiftDecimal) X(fmi3GetShiftFraction) X(fmi3SetIntervalDecimal)        \
    X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) X(fmi3EvaluateDiscreteStates)    \
    X(fmi3UpdateDiscreteStates) X(fmi3EnterContinuousTimeMode) X(fmi3CompletedIntegratorStep) X(fmi3SetTime)   \
    X(fmi3SetContinuousStates) X(fmi3GetContinuousStateDerivatives) X(fmi3GetEventIndicators)                  \
    X(fmi3GetContinuousStates) X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfEventIndicators)          \
    X(fmi3GetNumberOfContinuousStates) X(fmi3EnterStepMode) X(fmi3GetOutputDerivatives) X(fmi3DoStep)          \
    X(fmi3ActivateModelPartition)

#define MAX_VRS 512
#define H 1e-3

typedef struct {
    void *lib;
#define FIELD(name) name##TYPE *name;
    FMI3_FUNCTIONS(FIELD)
    const char *token;
    char resources[16384];
    fmi3ValueReference out[MAX_VRS], in[MAX_VRS];
    size_t n_out, n_in;
} Fmu;

static fmi3Boolean logging_on;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    fprintf(stderr, "log [%s] status %d %s: %s\n", env ? (const char *)env : "(NULL)", (int)status,
            category ? category : "", message ? message : "(NULL message)");
}

static size_t parse_vrs(const char *list, fmi3ValueReference *vrs)
{
    size_t n = 0;
    if (!list || strcmp(list, "-") == 0)
        return 0;
    char *copy = strdup(list), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok && n < MAX_VRS; tok = strtok_r(NULL, ",", &save))
        vrs[n++] = (fmi3ValueReference)strtoul(tok, NULL, 10);
    free(copy);
    return n;
}

static int load(Fmu *f, const char *dir, const char *model, const char *token, const char *out, const char *in)
{
    char path[8192];
    memset(f, 0, sizeof *f);
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, model);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        printf("load failed %s\n", dlerror());
        return 3;
    }
#define RESOLVE(name)                                                                              \
    if (!(f->name = (name##TYPE *)dlsym(f->lib, #name))) {                                          \
        printf("missing %s\n", #name);                                                             \
        return 3;                                                                                  \
    }
    FMI3_FUNCTIONS(RESOLVE)
    f->token = token;
    char *absolute = realpath(dir, NULL);
    snprintf(f->resources, sizeof f->resources, "%s/resources/", absolute ? absolute : dir);
    free(absolute);
    f->n_out = parse_vrs(out, f->out);
    f->n_in = parse_vrs(in, f->in);
    return 0;
}

static fmi3Instance instantiate_at(Fmu *f, const char *name, const char *resources)
{
    return f->fmi3InstantiateCoSimulation(name, f->token, resources, fmi3False, logging_on, fmi3False, fmi3False,
                                          NULL, 0, (fmi3InstanceEnvironment)name, logger, NULL);
}

static fmi3Instance instantiate(Fmu *f, const char *name)
{
    fmi3Instance c = instantiate_at(f, name, f->resources);
    printf("instance %s %s\n", name, c ? "OK" : "NULL");
    return c;
}

static void status(const char *function, fmi3Status s) { printf("status %s %d\n", function, (int)s); }

/* "life <function> <n>" where a lifecycle call is not OK */
static void life(const char *function, fmi3Status s)
{
    if (s != fmi3OK)
        printf("life %s %d\n", function, (int)s);
}

/* "status <function> <n> <label>": one of several probes of the same function in a case */
static void status_at(const char *function, fmi3Status s, const char *label)
{
    printf("status %s %d %s\n", function, (int)s, label);
}

static unsigned long long bits(double x)
{
    unsigned long long u;
    memcpy(&u, &x, sizeof u);
    return u;
}

static int format_outputs(Fmu *f, fmi3Instance c, const char *label, char *line, size_t size)
{
    fmi3Float64 v[MAX_VRS];
    fmi3Status s = f->fmi3GetFloat64(c, f->out, f->n_out, v, f->n_out);
    if (s > fmi3Warning) {
        snprintf(line, size, "life fmi3GetFloat64 %d %s", (int)s, label);
        return 0;
    }
    size_t n = (size_t)snprintf(line, size, "outputs %s ", label);
    for (size_t i = 0; i < f->n_out && n + 20 < size; ++i)
        n += (size_t)snprintf(line + n, size - n, "%s%016llx", i ? "," : "", bits(v[i]));
    return 1;
}

static void print_outputs(Fmu *f, fmi3Instance c, const char *label)
{
    char line[MAX_VRS * 20 + 256];
    format_outputs(f, c, label, line, sizeof line);
    printf("%s\n", line);
}

static fmi3Status worst(fmi3Status a, fmi3Status b) { return a > b ? a : b; }

static fmi3Status init(Fmu *f, fmi3Instance c, int quiet)
{
    fmi3Status s, w = fmi3OK;
#define LIFE(call, name)                                                                           \
    s = call;                                                                                      \
    if (s != fmi3OK && !quiet)                                                                     \
        printf("life %s %d\n", name, (int)s);                                                      \
    w = worst(w, s);
    LIFE(f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode")
    LIFE(f->fmi3ExitInitializationMode(c), "fmi3ExitInitializationMode")
    return w;
}

static fmi3Status do_step(Fmu *f, fmi3Instance c, double t, double h)
{
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = 0.0;
    return f->fmi3DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last);
}

static fmi3Status steps(Fmu *f, fmi3Instance c, long k0, long k1, int quiet)
{
    fmi3Float64 u[MAX_VRS];
    for (long k = k0; k < k1; ++k) {
        for (size_t i = 0; i < f->n_in; ++i)
            u[i] = 0.1 * (double)(i + 1) + 0.001 * (double)k;
        fmi3Status s = f->n_in ? f->fmi3SetFloat64(c, f->in, f->n_in, u, f->n_in) : fmi3OK;
        if (s != fmi3OK) {
            if (!quiet)
                printf("life fmi3SetFloat64 %d %ld\n", (int)s, k);
            return s;
        }
        double t = (double)k * H;
        s = do_step(f, c, t, (double)(k + 1) * H - t);
        if (s != fmi3OK) {
            if (!quiet)
                printf("life fmi3DoStep %d %ld\n", (int)s, k);
            return s;
        }
    }
    return fmi3OK;
}

static void finish(Fmu *f, fmi3Instance c)
{
    fmi3Status s = f->fmi3Terminate(c);
    if (s != fmi3OK)
        printf("life fmi3Terminate %d\n", (int)s);
    f->fmi3FreeInstance(c);
}

static void run_rest(Fmu *f, fmi3Instance c, const char *label, int initialised)
{
    if (!initialised)
        init(f, c, 0);
    steps(f, c, 0, 10, 0);
    print_outputs(f, c, label);
    finish(f, c);
}

/* -- case resource ---------------------------------------------------------------------------- */

static int run_resource(Fmu *f, int argc, char **argv)
{
    if (argc < 2)
        return 2;
    long n = atol(argv[0]);
    static char names[256][32];
    for (int i = 1; i < argc && i < 256; ++i) {
        char *name = names[i];
        snprintf(name, sizeof names[i], "loc%d", i - 1);
        const char *path = strcmp(argv[i], "@NULL") == 0 ? NULL : argv[i];
        fmi3Instance c = instantiate_at(f, name, path);
        printf("instance %s %s\n", name, c ? "OK" : "NULL");
        if (!c)
            continue;
        init(f, c, 0);
        steps(f, c, 0, n, 0);
        print_outputs(f, c, name);
        finish(f, c);
    }
    return 0;
}

/* -- case instantiate ------------------------------------------------------------------------- */

static int run_instantiate(Fmu *f, const char *variant)
{
    const char *name = "probe", *token = f->token;
    fmi3Instance c = NULL;
    if (strcmp(variant, "null_name") == 0)
        name = NULL;
    else if (strcmp(variant, "wrong_token") == 0)
        token = "{00000000-0000-0000-0000-000000000000}";
    else if (strcmp(variant, "null_token") == 0)
        token = NULL;
    else if (strcmp(variant, "model_exchange") != 0 && strcmp(variant, "ok") != 0 &&
             strcmp(variant, "terminate_then_free") != 0)
        return 2;
    if (strcmp(variant, "model_exchange") == 0)
        c = f->fmi3InstantiateModelExchange(name, token, f->resources, fmi3False, logging_on, (void *)"probe",
                                            logger);
    else
        c = f->fmi3InstantiateCoSimulation(name, token, f->resources, fmi3False, logging_on, fmi3False, fmi3False,
                                           NULL, 0, (void *)"probe", logger, NULL);
    printf("instance probe %s\n", c ? "OK" : "NULL");
    fflush(stdout);
    if (c && strcmp(variant, "terminate_then_free") == 0) /* not allowed before initialisation */
        status("fmi3Terminate", f->fmi3Terminate(c));
    fflush(stdout);
    if (c)
        f->fmi3FreeInstance(c); /* "ok": freed right after instantiate */
    fmi3Instance good = instantiate(f, "good");
    if (!good)
        return 4;
    run_rest(f, good, "good", 0);
    return 0;
}

/* -- case call -------------------------------------------------------------------------------- */

static size_t valid_state(Fmu *f, fmi3Instance c, fmi3Byte **bytes)
{
    fmi3FMUState state = NULL;
    size_t size = 0;
    fmi3Status s = f->fmi3GetFMUState(c, &state);
    if (s == fmi3OK)
        s = f->fmi3SerializedFMUStateSize(c, state, &size);
    *bytes = s == fmi3OK ? malloc(size ? size : 1) : NULL;
    if (s == fmi3OK)
        s = f->fmi3SerializeFMUState(c, state, *bytes, size);
    if (state)
        f->fmi3FreeFMUState(c, &state);
    if (s != fmi3OK) {
        printf("life valid_state %d\n", (int)s);
        return 0;
    }
    return size;
}

static void try_deserialize(Fmu *f, fmi3Instance c, const fmi3Byte *bytes, size_t size)
{
    fmi3FMUState state = NULL;
    fmi3Status s = f->fmi3DeserializeFMUState(c, bytes, size, &state);
    status("fmi3DeserializeFMUState", s);
    if (s <= fmi3Warning && state) {
        printf("state returned\n");
        f->fmi3FreeFMUState(c, &state);
    }
}

static fmi3Byte *read_file(const char *path, size_t *size)
{
    FILE *in = fopen(path, "rb");
    if (!in)
        return NULL;
    fseek(in, 0, SEEK_END);
    long n = ftell(in);
    fseek(in, 0, SEEK_SET);
    fmi3Byte *bytes = malloc(n > 0 ? (size_t)n : 1);
    *size = fread(bytes, 1, (size_t)n, in);
    fclose(in);
    return bytes;
}

static int run_call(Fmu *f, const char *row, const char *file)
{
    fmi3Instance c = instantiate(f, "probe");
    if (!c)
        return 4;
    fmi3ValueReference unknown[1] = {100000}, vr_out[1] = {f->out[0]}, vr_in[1] = {f->in[0]};
    fmi3Float64 r[1] = {1.0};
    fmi3Int32 i1[1] = {1};
    if (strcmp(row, "step_before_init") == 0) { /* instantiated, and then in initialization mode */
        status("fmi3DoStep", do_step(f, c, 0.0, H));
        f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
        status("fmi3DoStep", do_step(f, c, 0.0, H));
        fmi3Status s = f->fmi3ExitInitializationMode(c);
        if (s != fmi3OK)
            printf("life fmi3ExitInitializationMode %d\n", (int)s);
    } else {
        init(f, c, 0);
    }
    if (strcmp(row, "none") == 0 || strcmp(row, "step_before_init") == 0) {
    } else if (strcmp(row, "set_unknown") == 0) {
        for (int k = 0; k < 10; ++k)
            status("fmi3SetFloat64", f->fmi3SetFloat64(c, unknown, 1, r, 1));
    } else if (strcmp(row, "get_unknown") == 0) {
        for (int k = 0; k < 10; ++k)
            status("fmi3GetFloat64", f->fmi3GetFloat64(c, unknown, 1, r, 1));
    } else if (strcmp(row, "set_output") == 0) {
        r[0] = 123.0;
        status("fmi3SetFloat64", f->fmi3SetFloat64(c, vr_out, 1, r, 1));
    } else if (strcmp(row, "set_integer_on_real") == 0) {
        status("fmi3SetInt32", f->fmi3SetInt32(c, vr_in, 1, i1, 1));
    } else if (strcmp(row, "null_vr_set") == 0) {
        status("fmi3SetFloat64", f->fmi3SetFloat64(c, NULL, 1, r, 1));
    } else if (strcmp(row, "null_vr_get") == 0) {
        status("fmi3GetFloat64", f->fmi3GetFloat64(c, NULL, 1, r, 1));
    } else if (strcmp(row, "null_values_set") == 0) {
        status("fmi3SetFloat64", f->fmi3SetFloat64(c, vr_in, 1, NULL, 1));
    } else if (strcmp(row, "null_values_get") == 0) {
        status("fmi3GetFloat64", f->fmi3GetFloat64(c, vr_out, 1, NULL, 1));
    } else if (strcmp(row, "nvalues_short") == 0) {
        fmi3ValueReference two[2] = {f->out[0], f->out[1 % f->n_out]};
        status("fmi3GetFloat64", f->fmi3GetFloat64(c, two, 2, r, 1));
    } else if (strcmp(row, "zero_null") == 0) {
        status("fmi3SetFloat64", f->fmi3SetFloat64(c, NULL, 0, NULL, 0));
        status("fmi3GetFloat64", f->fmi3GetFloat64(c, NULL, 0, NULL, 0));
    } else if (strncmp(row, "step_", 5) == 0) {
        double t = 0.0, h = H;
        if (strcmp(row, "step_h0") == 0)
            h = 0.0;
        else if (strcmp(row, "step_hneg") == 0)
            h = -H;
        else if (strcmp(row, "step_hnan") == 0)
            h = NAN;
        else if (strcmp(row, "step_tnan") == 0)
            t = NAN;
        else if (strcmp(row, "step_tinf") == 0)
            t = INFINITY;
        else
            return 2;
        status("fmi3DoStep", do_step(f, c, t, h));
    } else if (strcmp(row, "ser_small") == 0) {
        fmi3FMUState state = NULL;
        size_t size = 0;
        fmi3Status s = f->fmi3GetFMUState(c, &state);
        if (s == fmi3OK)
            s = f->fmi3SerializedFMUStateSize(c, state, &size);
        if (s != fmi3OK) {
            printf("life state %d\n", (int)s);
        } else {
            printf("size %zu\n", size);
            size_t guard = size + 4096;
            unsigned char *buffer = malloc(16 + guard);
            memset(buffer, 0xA5, 16 + guard);
            status("fmi3SerializeFMUState", f->fmi3SerializeFMUState(c, state, (fmi3Byte *)buffer, 16));
            int intact = 1;
            for (size_t k = 16; k < 16 + guard; ++k)
                intact &= buffer[k] == 0xA5;
            printf("guard %s\n", intact ? "intact" : "overwritten");
            free(buffer);
        }
        if (state)
            f->fmi3FreeFMUState(c, &state);
    } else if (strcmp(row, "deser_garbage") == 0) {
        fmi3Byte garbage[64];
        unsigned x = 12345u;
        for (int k = 0; k < 64; ++k)
            garbage[k] = (fmi3Byte)((x = x * 1103515245u + 12345u) >> 16);
        try_deserialize(f, c, garbage, sizeof garbage);
    } else if (strcmp(row, "deser_truncated") == 0 || strcmp(row, "deser_flipped") == 0) {
        fmi3Byte *bytes = NULL;
        size_t size = valid_state(f, c, &bytes);
        if (size > 20) {
            printf("size %zu\n", size);
            if (strcmp(row, "deser_flipped") == 0) {
                bytes[size / 2] = (fmi3Byte)(bytes[size / 2] ^ 0xFF);
                try_deserialize(f, c, bytes, size);
            } else {
                try_deserialize(f, c, bytes, size - 10);
            }
        }
        free(bytes);
    } else if (strcmp(row, "deser_file") == 0) {
        size_t size = 0;
        fmi3Byte *bytes = file ? read_file(file, &size) : NULL;
        if (!bytes) {
            printf("cannot read %s\n", file ? file : "(no file given)");
            return 2;
        }
        try_deserialize(f, c, bytes, size);
        free(bytes);
    } else if (strcmp(row, "save_state") == 0) {
        fmi3Byte *bytes = NULL;
        size_t size = valid_state(f, c, &bytes);
        FILE *out = file ? fopen(file, "wb") : NULL;
        if (!size || !out || fwrite(bytes, 1, size, out) != size) {
            printf("cannot save a state to %s\n", file ? file : "(no file given)");
            return 2;
        }
        fclose(out);
        free(bytes);
        printf("saved %zu\n", size);
    } else if (strcmp(row, "free_twice") == 0) { /* as in fmi2_guard_host.c */
        fmi3FMUState state = NULL, copy = NULL;
        status_at("fmi3GetFMUState", f->fmi3GetFMUState(c, &state), "get");
        copy = state;
        status_at("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &state), "first");
        printf("pointer %s\n", state ? "kept" : "NULL");
        status_at("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &state), "again");
        status_at("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &copy), "copy");
    } else if (strcmp(row, "roundtrip") == 0) {
        steps(f, c, 0, 5, 0);
        print_outputs(f, c, "saved");
        fmi3FMUState state = NULL;
        size_t size = 0;
        status("fmi3GetFMUState", f->fmi3GetFMUState(c, &state));
        status("fmi3SerializedFMUStateSize", f->fmi3SerializedFMUStateSize(c, state, &size));
        fmi3Byte *bytes = malloc(size ? size : 1);
        status("fmi3SerializeFMUState", f->fmi3SerializeFMUState(c, state, bytes, size));
        status("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &state));
        steps(f, c, 5, 10, 0);
        print_outputs(f, c, "later");
        fmi3FMUState restored = NULL;
        status("fmi3DeserializeFMUState", f->fmi3DeserializeFMUState(c, bytes, size, &restored));
        status("fmi3SetFMUState", f->fmi3SetFMUState(c, restored));
        status("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &restored));
        free(bytes);
        print_outputs(f, c, "restored");
        steps(f, c, 5, 10, 0);
        print_outputs(f, c, "probe");
        finish(f, c);
        return 0;
    } else {
        printf("unknown row %s\n", row);
        return 2;
    }
    fflush(stdout);
    run_rest(f, c, "probe", 1);
    return 0;
}

/* -- case nvalues: nValues, the number of values the value references have ------------------------ */

static void print_values(const char *label, const fmi3Float64 v[], size_t n)
{
    printf("values %s ", label);
    for (size_t i = 0; i < n; ++i)
        printf("%s%016llx", i ? "," : "", bits(v[i]));
    printf("\n");
}

/* nvalues <probe> <array vr> <its number of values>: probes of fmi3Get/SetFloat64, each a call with
   the right nValues first ("right", the list then known to the loader) and then, but for
   array_right, the same list with nValues = SIZE_MAX ("max"):
     array_right, array_get_max, array_set_max   the array parameter, before initialisation (it is
                                                 fixed): its values read ("values array <hex>,..."),
                                                 set back, and read again after initialisation
                                                 ("values array_after")
     output_get_max, input_set_max               the first output, the first input, after initialisation
   then the usual 10 steps */
static int run_nvalues(Fmu *f, const char *probe, const char *array_text, const char *count_text)
{
    fmi3ValueReference array[1] = {(fmi3ValueReference)strtoul(array_text, NULL, 10)};
    fmi3ValueReference vr_out[1] = {f->out[0]}, vr_in[1] = {f->in[0]};
    size_t count = strtoul(count_text, NULL, 10);
    fmi3Float64 values[MAX_VRS] = {0}, r[1] = {0.5};
    int on_array = strncmp(probe, "array_", 6) == 0;
    if (count == 0 || count > MAX_VRS || !f->n_in ||
        !(strcmp(probe, "array_right") == 0 || strcmp(probe, "array_get_max") == 0 ||
          strcmp(probe, "array_set_max") == 0 || strcmp(probe, "output_get_max") == 0 ||
          strcmp(probe, "input_set_max") == 0))
        return 2;
    fmi3Instance c = instantiate(f, "probe");
    if (!c)
        return 4;
    if (on_array) {
        status_at("fmi3GetFloat64", f->fmi3GetFloat64(c, array, 1, values, count), "right");
        print_values("array", values, count);
        status_at("fmi3SetFloat64", f->fmi3SetFloat64(c, array, 1, values, count), "right");
        if (strcmp(probe, "array_get_max") == 0)
            status_at("fmi3GetFloat64", f->fmi3GetFloat64(c, array, 1, values, SIZE_MAX), "max");
        else if (strcmp(probe, "array_set_max") == 0)
            status_at("fmi3SetFloat64", f->fmi3SetFloat64(c, array, 1, values, SIZE_MAX), "max");
    }
    init(f, c, 0);
    if (on_array) {
        fmi3Float64 after[MAX_VRS] = {0};
        status_at("fmi3GetFloat64", f->fmi3GetFloat64(c, array, 1, after, count), "after");
        print_values("array_after", after, count);
    } else if (strcmp(probe, "output_get_max") == 0) {
        status_at("fmi3GetFloat64", f->fmi3GetFloat64(c, vr_out, 1, r, 1), "right");
        status_at("fmi3GetFloat64", f->fmi3GetFloat64(c, vr_out, 1, r, SIZE_MAX), "max");
    } else {
        status_at("fmi3SetFloat64", f->fmi3SetFloat64(c, vr_in, 1, r, 1), "right"); /* set again before each step */
        status_at("fmi3SetFloat64", f->fmi3SetFloat64(c, vr_in, 1, r, SIZE_MAX), "max");
    }
    fflush(stdout);
    run_rest(f, c, "probe", 1);
    return 0;
}

/* -- cases string, cycles and phase_state (as in fmi2_guard_host.c) ----------------------------- */

static const char *const NOT_UTF8[][2] = {
    {"ff_fe", "rk\xff\xfe"},             /* bytes that never occur in UTF-8 */
    {"overlong", "rk\xc0\xaf"},          /* '/' in two bytes */
    {"surrogate", "rk\xed\xa0\x80"},     /* U+D800 */
    {"above_max", "rk\xf4\x90\x80\x80"}, /* U+110000 */
    {"truncated", "rk\xe2\x82"},         /* two bytes of a three-byte character, then the end */
    {"continuation", "rk\x80x"},         /* a continuation byte with no start */
};
#define N_NOT_UTF8 (sizeof NOT_UTF8 / sizeof NOT_UTF8[0])

#define BIG_STRING (1u << 20)

/* A well-formed UTF-8 string of BIG_STRING bytes: "aé€𝄞" (1-, 2-, 3- and 4-byte characters) repeated. */
static char *big_string(void)
{
    static const char unit[] = "a\xc3\xa9\xe2\x82\xac\xf0\x9d\x84\x9e";
    char *s = malloc(BIG_STRING + 1);
    size_t n = 0;
    if (!s)
        return NULL;
    for (; n + sizeof unit - 1 <= BIG_STRING; n += sizeof unit - 1)
        memcpy(s + n, unit, sizeof unit - 1);
    while (n < BIG_STRING)
        s[n++] = 'a';
    s[n] = 0;
    return s;
}

static int run_string(Fmu *f, const char *vr_text, const char *valid)
{
    fmi3ValueReference vr[1] = {(fmi3ValueReference)strtoul(vr_text, NULL, 10)};
    fmi3Instance c = instantiate(f, "probe");
    if (!c)
        return 4;
    for (size_t i = 0; i < N_NOT_UTF8; ++i) {
        fmi3String v[1] = {NOT_UTF8[i][1]};
        status_at("fmi3SetString", f->fmi3SetString(c, vr, 1, v, 1), NOT_UTF8[i][0]);
    }
    char *big = big_string();
    if (!big)
        return 2;
    fmi3String v[1] = {big}, back[1] = {NULL};
    status_at("fmi3SetString", f->fmi3SetString(c, vr, 1, v, 1), "big");
    fmi3Status s = f->fmi3GetString(c, vr, 1, back, 1);
    status_at("fmi3GetString", s, "big");
    int read = s <= fmi3Warning && back[0];
    printf("string big %s %zu\n", read && strcmp(back[0], big) == 0 ? "same" : "differs", read ? strlen(back[0]) : 0);
    free(big);
    v[0] = valid;
    status_at("fmi3SetString", f->fmi3SetString(c, vr, 1, v, 1), "valid");
    fflush(stdout);
    run_rest(f, c, "probe", 0);
    return 0;
}

static int run_cycles(Fmu *f, long n, int initialise)
{
    long ok = 0, first = -1;
    int first_status = 0;
    for (long k = 0; k < n; ++k) {
        fmi3Instance c = instantiate_at(f, "cycle", f->resources);
        if (!c) {
            printf("instance cycle NULL %ld\n", k);
            return 4;
        }
        if (initialise)
            init(f, c, 0);
        fmi3FMUState state = NULL;
        fmi3Status s = f->fmi3GetFMUState(c, &state);
        if (s == fmi3OK && state)
            ++ok;
        else if (first < 0) {
            first = k;
            first_status = (int)s;
        }
        f->fmi3FreeInstance(c); /* its state is never freed by the host: it goes with the instance */
    }
    printf("cycles %ld ok %ld first_failure %ld %d\n", n, ok, first, first_status);
    fflush(stdout);
    fmi3Instance good = instantiate(f, "good");
    if (!good)
        return 4;
    run_rest(f, good, "good", 0);
    return 0;
}

static int run_phase_state(Fmu *f, const char *when, const char *via)
{
    int initializing = strcmp(when, "initializing") == 0, serialized = strcmp(via, "serialized") == 0;
    if ((!initializing && strcmp(when, "instantiated") != 0) || (!serialized && strcmp(via, "memory") != 0))
        return 2;
    fmi3Instance direct = instantiate(f, "direct");
    if (!direct)
        return 4;
    run_rest(f, direct, "direct", 0);
    fmi3Instance c = instantiate(f, "probe");
    if (!c)
        return 4;
    if (initializing)
        life("fmi3EnterInitializationMode", f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    fmi3FMUState state = NULL;
    fmi3Byte *bytes = NULL;
    size_t size = 0;
    if (serialized) {
        size = valid_state(f, c, &bytes);
        status_at("valid_state", size ? fmi3OK : fmi3Error, "taken");
    } else {
        status_at("fmi3GetFMUState", f->fmi3GetFMUState(c, &state), "taken");
    }
    if (initializing)
        life("fmi3ExitInitializationMode", f->fmi3ExitInitializationMode(c));
    else
        init(f, c, 0);
    steps(f, c, 0, 5, 0);
    print_outputs(f, c, "stepped");
    if (serialized) {
        status_at("fmi3DeserializeFMUState", f->fmi3DeserializeFMUState(c, bytes, size, &state), "taken");
        free(bytes);
    }
    status_at("fmi3SetFMUState", f->fmi3SetFMUState(c, state), "taken");
    status_at("fmi3DoStep", do_step(f, c, 0.0, H), "after_set");
    if (!initializing)
        status_at("fmi3EnterInitializationMode",
                  f->fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "after_set");
    status_at("fmi3ExitInitializationMode", f->fmi3ExitInitializationMode(c), "after_set");
    steps(f, c, 0, 10, 0);
    print_outputs(f, c, "probe");
    status_at("fmi3FreeFMUState", f->fmi3FreeFMUState(c, &state), "taken");
    finish(f, c);
    return 0;
}

/* -- case null ---------------------------------------------------------------------------------- */

static int call_null(Fmu *f, const char *fn, fmi3FMUState state)
{
    fmi3ValueReference vr[1] = {f->out[0]};
    fmi3Float64 d[1] = {0}, seed[1] = {1.0};
    fmi3Float32 f32[1] = {0};
    fmi3Int8 i8[1] = {0};
    fmi3UInt8 u8[1] = {0};
    fmi3Int16 i16[1] = {0};
    fmi3UInt16 u16[1] = {0};
    fmi3Int32 i32[1] = {0}, order[1] = {1};
    fmi3UInt32 u32[1] = {0};
    fmi3Int64 i64[1] = {0};
    fmi3UInt64 u64[1] = {0}, u64b[1] = {1};
    fmi3Boolean b[1] = {0}, b1 = 0, b2 = 0, b3 = 0, b4 = 0, b5 = 0;
    fmi3String s[1] = {""};
    fmi3Byte byte = 0;
    fmi3Binary bin[1] = {&byte};
    size_t sizes[1] = {1}, n = 0, e1[1] = {0}, e2[1] = {0};
    fmi3ValueReference indep[1] = {0};
    fmi3DependencyKind kinds[1];
    fmi3IntervalQualifier q[1];
    fmi3Clock clocks[1] = {0};
    fmi3FMUState st = state;
    fmi3Byte buffer[64] = {0};
    const fmi3String categories[1] = {"logAll"};
#define IS(name) (strcmp(fn, #name) == 0)
    if (IS(fmi3FreeInstance)) {
        f->fmi3FreeInstance(NULL);
        return -2;
    }
    if (IS(fmi3SetDebugLogging)) return f->fmi3SetDebugLogging(NULL, fmi3True, 1, categories);
    if (IS(fmi3EnterInitializationMode))
        return f->fmi3EnterInitializationMode(NULL, fmi3False, 0.0, 0.0, fmi3False, 0.0);
    if (IS(fmi3ExitInitializationMode)) return f->fmi3ExitInitializationMode(NULL);
    if (IS(fmi3EnterEventMode)) return f->fmi3EnterEventMode(NULL);
    if (IS(fmi3Terminate)) return f->fmi3Terminate(NULL);
    if (IS(fmi3Reset)) return f->fmi3Reset(NULL);
    if (IS(fmi3GetFloat32)) return f->fmi3GetFloat32(NULL, vr, 1, f32, 1);
    if (IS(fmi3GetFloat64)) return f->fmi3GetFloat64(NULL, vr, 1, d, 1);
    if (IS(fmi3GetInt8)) return f->fmi3GetInt8(NULL, vr, 1, i8, 1);
    if (IS(fmi3GetUInt8)) return f->fmi3GetUInt8(NULL, vr, 1, u8, 1);
    if (IS(fmi3GetInt16)) return f->fmi3GetInt16(NULL, vr, 1, i16, 1);
    if (IS(fmi3GetUInt16)) return f->fmi3GetUInt16(NULL, vr, 1, u16, 1);
    if (IS(fmi3GetInt32)) return f->fmi3GetInt32(NULL, vr, 1, i32, 1);
    if (IS(fmi3GetUInt32)) return f->fmi3GetUInt32(NULL, vr, 1, u32, 1);
    if (IS(fmi3GetInt64)) return f->fmi3GetInt64(NULL, vr, 1, i64, 1);
    if (IS(fmi3GetUInt64)) return f->fmi3GetUInt64(NULL, vr, 1, u64, 1);
    if (IS(fmi3GetBoolean)) return f->fmi3GetBoolean(NULL, vr, 1, b, 1);
    if (IS(fmi3GetString)) return f->fmi3GetString(NULL, vr, 1, s, 1);
    if (IS(fmi3GetBinary)) return f->fmi3GetBinary(NULL, vr, 1, sizes, bin, 1);
    if (IS(fmi3GetClock)) return f->fmi3GetClock(NULL, vr, 1, clocks);
    if (IS(fmi3SetFloat32)) return f->fmi3SetFloat32(NULL, vr, 1, f32, 1);
    if (IS(fmi3SetFloat64)) return f->fmi3SetFloat64(NULL, vr, 1, d, 1);
    if (IS(fmi3SetInt8)) return f->fmi3SetInt8(NULL, vr, 1, i8, 1);
    if (IS(fmi3SetUInt8)) return f->fmi3SetUInt8(NULL, vr, 1, u8, 1);
    if (IS(fmi3SetInt16)) return f->fmi3SetInt16(NULL, vr, 1, i16, 1);
    if (IS(fmi3SetUInt16)) return f->fmi3SetUInt16(NULL, vr, 1, u16, 1);
    if (IS(fmi3SetInt32)) return f->fmi3SetInt32(NULL, vr, 1, i32, 1);
    if (IS(fmi3SetUInt32)) return f->fmi3SetUInt32(NULL, vr, 1, u32, 1);
    if (IS(fmi3SetInt64)) return f->fmi3SetInt64(NULL, vr, 1, i64, 1);
    if (IS(fmi3SetUInt64)) return f->fmi3SetUInt64(NULL, vr, 1, u64, 1);
    if (IS(fmi3SetBoolean)) return f->fmi3SetBoolean(NULL, vr, 1, b, 1);
    if (IS(fmi3SetString)) return f->fmi3SetString(NULL, vr, 1, s, 1);
    if (IS(fmi3SetBinary)) return f->fmi3SetBinary(NULL, vr, 1, sizes, (const fmi3Binary *)bin, 1);
    if (IS(fmi3SetClock)) return f->fmi3SetClock(NULL, vr, 1, clocks);
    if (IS(fmi3GetNumberOfVariableDependencies)) return f->fmi3GetNumberOfVariableDependencies(NULL, vr[0], &n);
    if (IS(fmi3GetVariableDependencies)) return f->fmi3GetVariableDependencies(NULL, vr[0], e1, indep, e2, kinds, 1);
    if (IS(fmi3GetFMUState)) return f->fmi3GetFMUState(NULL, &st);
    if (IS(fmi3SetFMUState)) return f->fmi3SetFMUState(NULL, st);
    if (IS(fmi3FreeFMUState)) {
        fmi3FMUState none = NULL;
        return f->fmi3FreeFMUState(NULL, &none);
    }
    if (IS(fmi3SerializedFMUStateSize)) return f->fmi3SerializedFMUStateSize(NULL, st, &n);
    if (IS(fmi3SerializeFMUState)) return f->fmi3SerializeFMUState(NULL, st, buffer, sizeof buffer);
    if (IS(fmi3DeserializeFMUState)) return f->fmi3DeserializeFMUState(NULL, buffer, sizeof buffer, &st);
    if (IS(fmi3GetDirectionalDerivative)) return f->fmi3GetDirectionalDerivative(NULL, vr, 1, vr, 1, seed, 1, d, 1);
    if (IS(fmi3GetAdjointDerivative)) return f->fmi3GetAdjointDerivative(NULL, vr, 1, vr, 1, seed, 1, d, 1);
    if (IS(fmi3EnterConfigurationMode)) return f->fmi3EnterConfigurationMode(NULL);
    if (IS(fmi3ExitConfigurationMode)) return f->fmi3ExitConfigurationMode(NULL);
    if (IS(fmi3GetIntervalDecimal)) return f->fmi3GetIntervalDecimal(NULL, vr, 1, d, q);
    if (IS(fmi3GetIntervalFraction)) return f->fmi3GetIntervalFraction(NULL, vr, 1, u64, u64b, q);
    if (IS(fmi3GetShiftDecimal)) return f->fmi3GetShiftDecimal(NULL, vr, 1, d);
    if (IS(fmi3GetShiftFraction)) return f->fmi3GetShiftFraction(NULL, vr, 1, u64, u64b);
    if (IS(fmi3SetIntervalDecimal)) return f->fmi3SetIntervalDecimal(NULL, vr, 1, d);
    if (IS(fmi3SetIntervalFraction)) return f->fmi3SetIntervalFraction(NULL, vr, 1, u64, u64b);
    if (IS(fmi3SetShiftDecimal)) return f->fmi3SetShiftDecimal(NULL, vr, 1, d);
    if (IS(fmi3SetShiftFraction)) return f->fmi3SetShiftFraction(NULL, vr, 1, u64, u64b);
    if (IS(fmi3EvaluateDiscreteStates)) return f->fmi3EvaluateDiscreteStates(NULL);
    if (IS(fmi3UpdateDiscreteStates)) return f->fmi3UpdateDiscreteStates(NULL, &b1, &b2, &b3, &b4, &b5, d);
    if (IS(fmi3EnterContinuousTimeMode)) return f->fmi3EnterContinuousTimeMode(NULL);
    if (IS(fmi3CompletedIntegratorStep)) return f->fmi3CompletedIntegratorStep(NULL, fmi3True, &b1, &b2);
    if (IS(fmi3SetTime)) return f->fmi3SetTime(NULL, 0.0);
    if (IS(fmi3SetContinuousStates)) return f->fmi3SetContinuousStates(NULL, d, 1);
    if (IS(fmi3GetContinuousStateDerivatives)) return f->fmi3GetContinuousStateDerivatives(NULL, d, 1);
    if (IS(fmi3GetEventIndicators)) return f->fmi3GetEventIndicators(NULL, d, 1);
    if (IS(fmi3GetContinuousStates)) return f->fmi3GetContinuousStates(NULL, d, 1);
    if (IS(fmi3GetNominalsOfContinuousStates)) return f->fmi3GetNominalsOfContinuousStates(NULL, d, 1);
    if (IS(fmi3GetNumberOfEventIndicators)) return f->fmi3GetNumberOfEventIndicators(NULL, &n);
    if (IS(fmi3GetNumberOfContinuousStates)) return f->fmi3GetNumberOfContinuousStates(NULL, &n);
    if (IS(fmi3EnterStepMode)) return f->fmi3EnterStepMode(NULL);
    if (IS(fmi3GetOutputDerivatives)) return f->fmi3GetOutputDerivatives(NULL, vr, 1, order, d, 1);
    if (IS(fmi3DoStep)) return f->fmi3DoStep(NULL, 0.0, H, fmi3True, &b1, &b2, &b3, d);
    if (IS(fmi3ActivateModelPartition)) return f->fmi3ActivateModelPartition(NULL, vr[0], 0.0);
    return -1;
}

static int run_null(Fmu *f, const char *when, const char *fn)
{
    int after = strcmp(when, "after") == 0;
    fmi3Instance c = NULL;
    fmi3FMUState state = NULL;
    if (after) {
        if (!(c = instantiate(f, "probe")))
            return 4;
        init(f, c, 0);
        f->fmi3GetFMUState(c, &state);
    }
    fflush(stdout);
    int s = call_null(f, fn, state);
    if (s == -1) {
        printf("unknown function %s\n", fn);
        return 2;
    }
    if (s == -2)
        printf("status %s void\n", fn);
    else
        status(fn, (fmi3Status)s);
    fflush(stdout);
    if (after) {
        if (state)
            f->fmi3FreeFMUState(c, &state);
        run_rest(f, c, "probe", 1);
    } else {
        if (!(c = instantiate(f, "probe")))
            return 4;
        run_rest(f, c, "probe", 0);
    }
    return 0;
}

/* -- cases threads and thread_exit -------------------------------------------------------------- */

typedef struct {
    Fmu *f;
    const char *name;
    long steps;
    pthread_barrier_t *before, *between;
    fmi3Instance c;
    fmi3Status worst;
    char outputs[MAX_VRS * 20 + 256];
} Job;

static void *job_instantiate(void *p)
{
    Job *j = (Job *)p;
    if (j->before)
        pthread_barrier_wait(j->before);
    j->c = instantiate_at(j->f, j->name, j->f->resources);
    j->worst = j->c ? fmi3OK : fmi3Error;
    if (j->c) /* initialised even with no steps: terminate and free are then legal */
        j->worst = worst(j->worst, init(j->f, j->c, 1));
    return NULL;
}

static void job_steps(Job *j)
{
    if (j->c && j->steps > 0 && j->worst <= fmi3Warning) {
        j->worst = worst(j->worst, steps(j->f, j->c, 0, j->steps, 1));
        format_outputs(j->f, j->c, j->name, j->outputs, sizeof j->outputs);
    }
}

static void *job_both(void *p)
{
    Job *j = (Job *)p;
    job_instantiate(p);
    pthread_barrier_wait(j->between); /* both threads wait here, instantiated or not: the steps start together */
    job_steps(j);
    return NULL;
}

static int run_threads(Fmu *a, Fmu *b, const char *mode, long tries, long n)
{
    int threaded = strcmp(mode, "race") == 0;
    if (!threaded && strcmp(mode, "seq") != 0)
        return 2;
    static char names[2][64][32];
    for (long k = 0; k < tries && k < 64; ++k) { /* the names stay: they are the instances' environments */
        snprintf(names[0][k], sizeof names[0][k], "A%ld", k);
        snprintf(names[1][k], sizeof names[1][k], "B%ld", k);
        Job jobs[2] = {{a, names[0][k], n, NULL, NULL, NULL, fmi3OK, ""},
                       {b, names[1][k], n, NULL, NULL, NULL, fmi3OK, ""}};
        if (threaded) {
            pthread_barrier_t before, between;
            pthread_barrier_init(&before, NULL, 2);
            pthread_barrier_init(&between, NULL, 2);
            pthread_t threads[2];
            for (int i = 0; i < 2; ++i) {
                jobs[i].before = &before;
                jobs[i].between = &between;
                pthread_create(&threads[i], NULL, job_both, &jobs[i]);
            }
            for (int i = 0; i < 2; ++i)
                pthread_join(threads[i], NULL);
            pthread_barrier_destroy(&before);
            pthread_barrier_destroy(&between);
        } else {
            job_instantiate(&jobs[0]);
            job_instantiate(&jobs[1]);
            job_steps(&jobs[0]);
            job_steps(&jobs[1]);
        }
        printf("try %ld %s %s %s %s\n", k, jobs[0].c ? "OK" : "NULL", jobs[1].c ? "OK" : "NULL",
               jobs[0].worst == fmi3OK ? "ok" : "failed", jobs[1].worst == fmi3OK ? "ok" : "failed");
        for (int i = 0; i < 2; ++i) {
            if (jobs[i].outputs[0])
                printf("%s\n", jobs[i].outputs);
            if (jobs[i].c)
                finish(jobs[i].f, jobs[i].c);
        }
        fflush(stdout);
    }
    return 0;
}

static int run_thread_exit(Fmu *f)
{
    Job job = {f, "probe", 0, NULL, NULL, NULL, fmi3OK, ""};
    pthread_t thread;
    pthread_create(&thread, NULL, job_instantiate, &job);
    pthread_join(thread, NULL);
    printf("instance probe %s\n", job.c ? "OK" : "NULL");
    fflush(stdout);
    if (!job.c)
        return 4;
    run_rest(f, job.c, "probe", 0);
    return 0;
}

/* -- main ------------------------------------------------------------------------------------- */

#ifdef GUARD_LIBRARY
__attribute__((visibility("default"))) int guard_main(int argc, char **argv);
#define ENTRY guard_main
#else
#define ENTRY main
#endif

int ENTRY(int argc, char **argv)
{
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (getenv("GUARD_SETLOCALE"))
        setlocale(LC_ALL, getenv("GUARD_SETLOCALE"));
    logging_on = getenv("GUARD_LOGGING") && strcmp(getenv("GUARD_LOGGING"), "1") == 0;
    if (argc < 7) {
        fprintf(stderr, "usage: %s <case> <fmu dir> <model> <token> <out vrs> <in vrs> [case args]\n", argv[0]);
        return 2;
    }
    static Fmu fmu, second;
    int rc = load(&fmu, argv[2], argv[3], argv[4], argv[5], argv[6]);
    if (rc)
        return rc;
    const char *name = argv[1];
    int n = argc - 7;
    char **rest = argv + 7;
    if (strcmp(name, "resource") == 0)
        rc = run_resource(&fmu, n, rest);
    else if (strcmp(name, "instantiate") == 0 && n == 1)
        rc = run_instantiate(&fmu, rest[0]);
    else if (strcmp(name, "call") == 0 && n >= 1)
        rc = run_call(&fmu, rest[0], n > 1 ? rest[1] : NULL);
    else if (strcmp(name, "null") == 0 && n == 2)
        rc = run_null(&fmu, rest[0], rest[1]);
    else if (strcmp(name, "nvalues") == 0 && n == 3)
        rc = run_nvalues(&fmu, rest[0], rest[1], rest[2]);
    else if (strcmp(name, "string") == 0 && n == 2)
        rc = run_string(&fmu, rest[0], rest[1]);
    else if (strcmp(name, "cycles") == 0 && n == 2)
        rc = run_cycles(&fmu, atol(rest[0]), atoi(rest[1]));
    else if (strcmp(name, "phase_state") == 0 && n == 2)
        rc = run_phase_state(&fmu, rest[0], rest[1]);
    else if (strcmp(name, "threads") == 0 && n == 8) {
        if ((rc = load(&second, rest[3], rest[4], rest[5], rest[6], rest[7])))
            return rc;
        rc = run_threads(&fmu, &second, rest[0], atol(rest[1]), atol(rest[2]));
    } else if (strcmp(name, "thread_exit") == 0)
        rc = run_thread_exit(&fmu);
    else
        rc = 2;
    if (rc == 2)
        fprintf(stderr, "bad arguments for case %s\n", name);
    if (rc == 0)
        printf("done\n");
    fflush(stdout);
    return rc;
}
