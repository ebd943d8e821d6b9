/*
 * A hostile FMI 2.0 Co-Simulation host in C, for tests/test_fmu_guard.py: every argument an FMU
 * must survive (issue "FMUs that never crash their host").  No libpython linked, no LD_PRELOAD.
 *
 *   fmi2_guard_host <case> <fmu dir> <modelIdentifier> <guid> <out vr,...> <in vr,...|-> [case args]
 *
 * dlopens <dir>/binaries/linux64/<modelIdentifier>.so (RTLD_LOCAL).  A "run" is: setupExperiment
 * (t0 = 0, no stop time), enter/exitInitializationMode, then steps k = 0, 1, ... from t_k = k h to
 * t_{k+1} (h = 1e-3), each after setting input i to 0.1 (i + 1) + 0.001 k.  Cases:
 *   resource <steps> <location>...   one instance per location (@NULL: a NULL pointer), named
 *                                    loc<i>; each that is not NULL is run for <steps> steps
 *   instantiate <variant>            null_name null_functions null_logger model_exchange wrong_guid
 *                                    null_guid; ok (freed right after instantiate);
 *                                    terminate_then_free (fmi2Terminate before initialisation, then
 *                                    freed); then a good instance is run for 10 steps
 *   call <row> [file]                one bad call (or a few) on a live instance, then 10 steps (see
 *                                    run_call for the rows); row "none" calls nothing bad
 *   null <before|after> <function>   <function> called with a NULL instance before any instance
 *                                    exists, or while one is live; then (another) instance runs
 *   threads <race|seq> <tries> <steps> <dir2> <model2> <guid2> <out2> <in2>
 *                                    two instances (the second FMU's) instantiated at the same
 *                                    moment on two threads (a pthread barrier right before), run
 *                                    <steps> steps each at the same time on their threads; "seq"
 *                                    does the same on the main thread, one after the other
 *   thread_exit                      instantiate on a thread that then exits; run on the main thread
 *   string <vr> <valid>              fmi2SetString on the String parameter <vr> before initialisation:
 *                                    bytes that are not UTF-8, a valid 1 MB string (read back), then
 *                                    <valid>; then 10 steps (see run_string)
 *   cycles <n> <0|1>                 n times instantiate, (initialise,) fmi2GetFMUstate, free the
 *                                    instance and never the state; then a good instance runs
 *   phase_state <instantiated|initializing> <memory|serialized>
 *                                    a state taken before or in initialisation, set into the same
 *                                    instance after 5 steps; then a step, the rest of initialisation,
 *                                    10 steps, beside an instance run without it (run_phase_state)
 *
 * Machine-readable lines on stdout (flushed line by line):
 *   instance <label> OK|NULL         what fmi2Instantiate returned
 *   status <function> <n>            the status of a probed call (void: for fmi2FreeInstance)
 *   status <function> <n> <label>    the same, for one of several probes in a case
 *   life <function> <n> [k]          a lifecycle call (setup, init, step, terminate) that was not OK
 *   outputs <label> <hex>,...        the outputs, the bits of each fmi2Real as 16 hex digits
 *   guard intact|overwritten         (call ser_small) the bytes after the 16-byte buffer
 *   pointer NULL|kept                (call free_twice) the caller's pointer after fmi2FreeFMUstate
 *   string big same|differs <n>      (string) the 1 MB string read back, and its length
 *   cycles <n> ok <k> first_failure <cycle|-1> <status>   (cycles) how many GetFMUstate were OK
 *   done                             the case ran to its end
 * Log messages go to stderr: "log [<instance>] status <n> <category>: <message>" (the message
 * formatted as FMI 2.0 says: a printf format with its arguments).
 * The environment: GUARD_LOGGING=1 instantiates with loggingOn; GUARD_SETLOCALE=<locale> calls
 * setlocale(LC_ALL, <locale>) first (unset: no call, the C locale).
 * Exit codes: 0 the case ran, 2 usage, 3 load failure, 4 an instance needed for the case is NULL.
 *
 * Compiled with -DGUARD_LIBRARY -shared -fPIC it is a library exporting guard_main(argc, argv),
 * for running the same cases inside a process that has Python (ctypes).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <locale.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define FMI2_FUNCTIONS(X)                                                                          \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetDebugLogging) X(fmi2SetupExperiment)           \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)      \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal)              \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)      \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate)                      \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)       \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus)                \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define MAX_VRS 512
#define H 1e-3

typedef struct {
    void *lib;
#define FIELD(name) name##TYPE *name;
    FMI2_FUNCTIONS(FIELD)
    const char *guid;
    char resources[16384];
    fmi2ValueReference out[MAX_VRS], in[MAX_VRS];
    size_t n_out, n_in;
} Fmu;

static fmi2Boolean logging_on;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    char text[16384];
    va_list args;
    va_start(args, message);
    if (message)
        vsnprintf(text, sizeof text, message, args);
    else
        snprintf(text, sizeof text, "(NULL message)");
    va_end(args);
    fprintf(stderr, "log [%s] status %d %s: %s\n", name ? name : "(NULL)", (int)status, category ? category : "",
            text);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* RFC 3986: every byte but the unreserved ones and '/' as %XX (upper case). */
static void percent_encode(const char *in, char *out, size_t size)
{
    static const char *hex = "0123456789ABCDEF";
    size_t n = 0;
    for (const unsigned char *c = (const unsigned char *)in; *c && n + 4 < size; ++c) {
        if ((*c >= 'A' && *c <= 'Z') || (*c >= 'a' && *c <= 'z') || (*c >= '0' && *c <= '9') || strchr("-._~/", *c)) {
            out[n++] = (char)*c;
        } else {
            out[n++] = '%';
            out[n++] = hex[*c >> 4];
            out[n++] = hex[*c & 15];
        }
    }
    out[n] = 0;
}

static size_t parse_vrs(const char *list, fmi2ValueReference *vrs)
{
    size_t n = 0;
    if (!list || strcmp(list, "-") == 0)
        return 0;
    char *copy = strdup(list), *save = NULL;
    for (char *tok = strtok_r(copy, ",", &save); tok && n < MAX_VRS; tok = strtok_r(NULL, ",", &save))
        vrs[n++] = (fmi2ValueReference)strtoul(tok, NULL, 10);
    free(copy);
    return n;
}

/* 0, or 3 after printing why (a missing file or symbol). */
static int load(Fmu *f, const char *dir, const char *model, const char *guid, const char *out, const char *in)
{
    char path[8192], encoded[16000];
    memset(f, 0, sizeof *f);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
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
    FMI2_FUNCTIONS(RESOLVE)
    f->guid = guid;
    char *absolute = realpath(dir, NULL); /* a file URI names an absolute path */
    percent_encode(absolute ? absolute : dir, encoded, sizeof encoded);
    free(absolute);
    snprintf(f->resources, sizeof f->resources, "file://%s/resources", encoded);
    f->n_out = parse_vrs(out, f->out);
    f->n_in = parse_vrs(in, f->in);
    return 0;
}

static fmi2Component instantiate(Fmu *f, const char *name)
{
    fmi2Component c = f->fmi2Instantiate(name, fmi2CoSimulation, f->guid, f->resources, &callbacks, fmi2False,
                                         logging_on);
    printf("instance %s %s\n", name, c ? "OK" : "NULL");
    return c;
}

static void status(const char *function, fmi2Status s) { printf("status %s %d\n", function, (int)s); }

/* "life <function> <n>" where a lifecycle call is not OK */
static void life(const char *function, fmi2Status s)
{
    if (s != fmi2OK)
        printf("life %s %d\n", function, (int)s);
}

/* "status <function> <n> <label>": one of several probes of the same function in a case */
static void status_at(const char *function, fmi2Status s, const char *label)
{
    printf("status %s %d %s\n", function, (int)s, label);
}

static unsigned long long bits(double x)
{
    unsigned long long u;
    memcpy(&u, &x, sizeof u);
    return u;
}

/* The outputs' bits into line[] ("outputs <label> <hex>,..."); 0 if fmi2GetReal failed. */
static int format_outputs(Fmu *f, fmi2Component c, const char *label, char *line, size_t size)
{
    fmi2Real v[MAX_VRS];
    fmi2Status s = f->fmi2GetReal(c, f->out, f->n_out, v);
    if (s > fmi2Warning) {
        snprintf(line, size, "life fmi2GetReal %d %s", (int)s, label);
        return 0;
    }
    size_t n = (size_t)snprintf(line, size, "outputs %s ", label);
    for (size_t i = 0; i < f->n_out && n + 20 < size; ++i)
        n += (size_t)snprintf(line + n, size - n, "%s%016llx", i ? "," : "", bits(v[i]));
    return 1;
}

static void print_outputs(Fmu *f, fmi2Component c, const char *label)
{
    char line[MAX_VRS * 20 + 256];
    format_outputs(f, c, label, line, sizeof line);
    printf("%s\n", line);
}

static fmi2Status worst(fmi2Status a, fmi2Status b) { return a > b ? a : b; }

/* setupExperiment, enter/exitInitializationMode; a call that is not OK is printed (quiet: not). */
static fmi2Status init(Fmu *f, fmi2Component c, int quiet)
{
    fmi2Status s, w = fmi2OK;
#define LIFE(call, name)                                                                           \
    s = call;                                                                                      \
    if (s != fmi2OK && !quiet)                                                                     \
        printf("life %s %d\n", name, (int)s);                                                      \
    w = worst(w, s);
    LIFE(f->fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment")
    LIFE(f->fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode")
    LIFE(f->fmi2ExitInitializationMode(c), "fmi2ExitInitializationMode")
    return w;
}

/* Steps k0 .. k1 - 1 (inputs set before each); stops at the first step that is not OK. */
static fmi2Status steps(Fmu *f, fmi2Component c, long k0, long k1, int quiet)
{
    fmi2Real u[MAX_VRS];
    for (long k = k0; k < k1; ++k) {
        for (size_t i = 0; i < f->n_in; ++i)
            u[i] = 0.1 * (double)(i + 1) + 0.001 * (double)k;
        fmi2Status s = f->n_in ? f->fmi2SetReal(c, f->in, f->n_in, u) : fmi2OK;
        if (s != fmi2OK) {
            if (!quiet)
                printf("life fmi2SetReal %d %ld\n", (int)s, k);
            return s;
        }
        double t = (double)k * H;
        s = f->fmi2DoStep(c, t, (double)(k + 1) * H - t, fmi2True);
        if (s != fmi2OK) {
            if (!quiet)
                printf("life fmi2DoStep %d %ld\n", (int)s, k);
            return s;
        }
    }
    return fmi2OK;
}

static void finish(Fmu *f, fmi2Component c)
{
    fmi2Status s = f->fmi2Terminate(c);
    if (s != fmi2OK)
        printf("life fmi2Terminate %d\n", (int)s);
    f->fmi2FreeInstance(c);
}

/* A run of 10 steps of a live instance that is past instantiate: init, steps, outputs, terminate, free. */
static void run_rest(Fmu *f, fmi2Component c, const char *label, int initialised)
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
    for (int i = 1; i < argc; ++i) {
        char name[32];
        snprintf(name, sizeof name, "loc%d", i - 1);
        const char *location = strcmp(argv[i], "@NULL") == 0 ? NULL : argv[i];
        fmi2Component c = f->fmi2Instantiate(name, fmi2CoSimulation, f->guid, location, &callbacks, fmi2False,
                                             logging_on);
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
    fmi2CallbackFunctions no_logger = {NULL, calloc, free, NULL, NULL};
    const char *name = "probe", *guid = f->guid;
    const fmi2CallbackFunctions *functions = &callbacks;
    fmi2Type type = fmi2CoSimulation;
    if (strcmp(variant, "null_name") == 0)
        name = NULL;
    else if (strcmp(variant, "null_functions") == 0)
        functions = NULL;
    else if (strcmp(variant, "null_logger") == 0)
        functions = &no_logger;
    else if (strcmp(variant, "model_exchange") == 0)
        type = fmi2ModelExchange;
    else if (strcmp(variant, "wrong_guid") == 0)
        guid = "{00000000-0000-0000-0000-000000000000}";
    else if (strcmp(variant, "null_guid") == 0)
        guid = NULL;
    else if (strcmp(variant, "ok") != 0 && strcmp(variant, "terminate_then_free") != 0)
        return 2;
    fmi2Component c = f->fmi2Instantiate(name, type, guid, f->resources, functions, fmi2False, logging_on);
    printf("instance probe %s\n", c ? "OK" : "NULL");
    fflush(stdout);
    if (c && strcmp(variant, "terminate_then_free") == 0) /* not allowed before initialisation */
        status("fmi2Terminate", f->fmi2Terminate(c));
    fflush(stdout);
    if (c)
        f->fmi2FreeInstance(c); /* "ok": freed right after instantiate */
    fmi2Component good = instantiate(f, "good");
    if (!good)
        return 4;
    run_rest(f, good, "good", 0);
    return 0;
}

/* -- case call -------------------------------------------------------------------------------- */

/* A valid serialized state of c into *bytes (malloc'd); its size, 0 if a call failed (printed). */
static size_t valid_state(Fmu *f, fmi2Component c, fmi2Byte **bytes)
{
    fmi2FMUstate state = NULL;
    size_t size = 0;
    fmi2Status s = f->fmi2GetFMUstate(c, &state);
    if (s == fmi2OK)
        s = f->fmi2SerializedFMUstateSize(c, state, &size);
    *bytes = s == fmi2OK ? malloc(size ? size : 1) : NULL;
    if (s == fmi2OK)
        s = f->fmi2SerializeFMUstate(c, state, *bytes, size);
    if (state)
        f->fmi2FreeFMUstate(c, &state);
    if (s != fmi2OK) {
        printf("life valid_state %d\n", (int)s);
        return 0;
    }
    return size;
}

static void try_deserialize(Fmu *f, fmi2Component c, const fmi2Byte *bytes, size_t size)
{
    fmi2FMUstate state = NULL;
    fmi2Status s = f->fmi2DeSerializeFMUstate(c, bytes, size, &state);
    status("fmi2DeSerializeFMUstate", s);
    if (s <= fmi2Warning && state) {
        printf("state returned\n");
        f->fmi2FreeFMUstate(c, &state);
    }
}

static fmi2Byte *read_file(const char *path, size_t *size)
{
    FILE *in = fopen(path, "rb");
    if (!in)
        return NULL;
    fseek(in, 0, SEEK_END);
    long n = ftell(in);
    fseek(in, 0, SEEK_SET);
    fmi2Byte *bytes = malloc(n > 0 ? (size_t)n : 1);
    *size = fread(bytes, 1, (size_t)n, in);
    fclose(in);
    return bytes;
}

static int run_call(Fmu *f, const char *row, const char *file)
{
    fmi2Component c = instantiate(f, "probe");
    if (!c)
        return 4;
    fmi2ValueReference unknown[1] = {100000}, vr_out[1] = {f->out[0]}, vr_in[1] = {f->in[0]};
    fmi2Real r[1] = {1.0};
    fmi2Integer i1[1] = {1};
    if (strcmp(row, "step_before_init") == 0) { /* instantiated, and then in initialization mode */
        status("fmi2DoStep", f->fmi2DoStep(c, 0.0, H, fmi2True));
        f->fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        f->fmi2EnterInitializationMode(c);
        status("fmi2DoStep", f->fmi2DoStep(c, 0.0, H, fmi2True));
        fmi2Status s = f->fmi2ExitInitializationMode(c);
        if (s != fmi2OK)
            printf("life fmi2ExitInitializationMode %d\n", (int)s);
    } else {
        init(f, c, 0);
    }
    if (strcmp(row, "none") == 0 || strcmp(row, "step_before_init") == 0) {
    } else if (strcmp(row, "set_unknown") == 0) {
        for (int k = 0; k < 10; ++k)
            status("fmi2SetReal", f->fmi2SetReal(c, unknown, 1, r));
    } else if (strcmp(row, "get_unknown") == 0) {
        for (int k = 0; k < 10; ++k)
            status("fmi2GetReal", f->fmi2GetReal(c, unknown, 1, r));
    } else if (strcmp(row, "set_output") == 0) {
        r[0] = 123.0;
        status("fmi2SetReal", f->fmi2SetReal(c, vr_out, 1, r));
    } else if (strcmp(row, "set_integer_on_real") == 0) {
        status("fmi2SetInteger", f->fmi2SetInteger(c, vr_in, 1, i1));
    } else if (strcmp(row, "null_vr_set") == 0) {
        status("fmi2SetReal", f->fmi2SetReal(c, NULL, 1, r));
    } else if (strcmp(row, "null_vr_get") == 0) {
        status("fmi2GetReal", f->fmi2GetReal(c, NULL, 1, r));
    } else if (strcmp(row, "null_values_set") == 0) {
        status("fmi2SetReal", f->fmi2SetReal(c, vr_in, 1, NULL));
    } else if (strcmp(row, "null_values_get") == 0) {
        status("fmi2GetReal", f->fmi2GetReal(c, vr_out, 1, NULL));
    } else if (strcmp(row, "zero_null") == 0) {
        status("fmi2SetReal", f->fmi2SetReal(c, NULL, 0, NULL));
        status("fmi2GetReal", f->fmi2GetReal(c, NULL, 0, NULL));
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
        status("fmi2DoStep", f->fmi2DoStep(c, t, h, fmi2True));
    } else if (strcmp(row, "ser_small") == 0) {
        fmi2FMUstate state = NULL;
        size_t size = 0;
        fmi2Status s = f->fmi2GetFMUstate(c, &state);
        if (s == fmi2OK)
            s = f->fmi2SerializedFMUstateSize(c, state, &size);
        if (s != fmi2OK) {
            printf("life state %d\n", (int)s);
        } else {
            printf("size %zu\n", size);
            size_t guard = size + 4096;
            unsigned char *buffer = malloc(16 + guard);
            memset(buffer, 0xA5, 16 + guard);
            status("fmi2SerializeFMUstate", f->fmi2SerializeFMUstate(c, state, (fmi2Byte *)buffer, 16));
            int intact = 1;
            for (size_t k = 16; k < 16 + guard; ++k)
                intact &= buffer[k] == 0xA5;
            printf("guard %s\n", intact ? "intact" : "overwritten");
            free(buffer);
        }
        if (state)
            f->fmi2FreeFMUstate(c, &state);
    } else if (strcmp(row, "deser_garbage") == 0) {
        fmi2Byte garbage[64];
        unsigned x = 12345u;
        for (int k = 0; k < 64; ++k) /* a fixed pseudo-random sequence */
            garbage[k] = (fmi2Byte)((x = x * 1103515245u + 12345u) >> 16);
        try_deserialize(f, c, garbage, sizeof garbage);
    } else if (strcmp(row, "deser_truncated") == 0 || strcmp(row, "deser_flipped") == 0) {
        fmi2Byte *bytes = NULL;
        size_t size = valid_state(f, c, &bytes);
        if (size > 20) {
            printf("size %zu\n", size);
            if (strcmp(row, "deser_flipped") == 0) {
                bytes[size / 2] = (fmi2Byte)(bytes[size / 2] ^ 0xFF);
                try_deserialize(f, c, bytes, size);
            } else {
                try_deserialize(f, c, bytes, size - 10);
            }
        }
        free(bytes);
    } else if (strcmp(row, "deser_file") == 0) {
        size_t size = 0;
        fmi2Byte *bytes = file ? read_file(file, &size) : NULL;
        if (!bytes) {
            printf("cannot read %s\n", file ? file : "(no file given)");
            return 2;
        }
        try_deserialize(f, c, bytes, size);
        free(bytes);
    } else if (strcmp(row, "save_state") == 0) { /* a valid state of this FMU, for another's deser_file */
        fmi2Byte *bytes = NULL;
        size_t size = valid_state(f, c, &bytes);
        FILE *out = file ? fopen(file, "wb") : NULL;
        if (!size || !out || fwrite(bytes, 1, size, out) != size) {
            printf("cannot save a state to %s\n", file ? file : "(no file given)");
            return 2;
        }
        fclose(out);
        free(bytes);
        printf("saved %zu\n", size);
    } else if (strcmp(row, "free_twice") == 0) {
        /* FMI: fmi2FreeFMUstate leaves NULL in the caller's pointer, and freeing NULL does nothing;
           a copy of the freed pointer is a state that no longer exists */
        fmi2FMUstate state = NULL, copy = NULL;
        status_at("fmi2GetFMUstate", f->fmi2GetFMUstate(c, &state), "get");
        copy = state;
        status_at("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &state), "first");
        printf("pointer %s\n", state ? "kept" : "NULL");
        status_at("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &state), "again");
        status_at("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &copy), "copy");
    } else if (strcmp(row, "roundtrip") == 0) {
        /* 5 steps, save (serialized), 5 steps, restore: the outputs of step 5 again, and the 10-step
           outputs after stepping on from there */
        steps(f, c, 0, 5, 0);
        print_outputs(f, c, "saved");
        fmi2FMUstate state = NULL;
        size_t size = 0;
        status("fmi2GetFMUstate", f->fmi2GetFMUstate(c, &state));
        status("fmi2SerializedFMUstateSize", f->fmi2SerializedFMUstateSize(c, state, &size));
        fmi2Byte *bytes = malloc(size ? size : 1);
        status("fmi2SerializeFMUstate", f->fmi2SerializeFMUstate(c, state, bytes, size));
        status("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &state));
        steps(f, c, 5, 10, 0);
        print_outputs(f, c, "later");
        fmi2FMUstate restored = NULL;
        status("fmi2DeSerializeFMUstate", f->fmi2DeSerializeFMUstate(c, bytes, size, &restored));
        status("fmi2SetFMUstate", f->fmi2SetFMUstate(c, restored));
        status("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &restored));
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

/* -- cases string, cycles and phase_state --------------------------------------------------------- */

/* Byte strings that are not UTF-8, each with the label of its status line. */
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

/* string <vr> <valid>: before initialisation (the String parameter <vr> is fixed), fmi2SetString with
   each of NOT_UTF8 (labelled), with a valid 1 MB string ("big", then read back: "string big
   same|differs <length>"), then with <valid> (a value the FMU initialises with, "valid"); then the
   usual run of 10 steps */
static int run_string(Fmu *f, const char *vr_text, const char *valid)
{
    fmi2ValueReference vr[1] = {(fmi2ValueReference)strtoul(vr_text, NULL, 10)};
    fmi2Component c = instantiate(f, "probe");
    if (!c)
        return 4;
    for (size_t i = 0; i < N_NOT_UTF8; ++i) {
        fmi2String v[1] = {NOT_UTF8[i][1]};
        status_at("fmi2SetString", f->fmi2SetString(c, vr, 1, v), NOT_UTF8[i][0]);
    }
    char *big = big_string();
    if (!big)
        return 2;
    fmi2String v[1] = {big}, back[1] = {NULL};
    status_at("fmi2SetString", f->fmi2SetString(c, vr, 1, v), "big");
    fmi2Status s = f->fmi2GetString(c, vr, 1, back);
    status_at("fmi2GetString", s, "big");
    int read = s <= fmi2Warning && back[0];
    printf("string big %s %zu\n", read && strcmp(back[0], big) == 0 ? "same" : "differs", read ? strlen(back[0]) : 0);
    free(big);
    v[0] = valid;
    status_at("fmi2SetString", f->fmi2SetString(c, vr, 1, v), "valid");
    fflush(stdout);
    run_rest(f, c, "probe", 0);
    return 0;
}

/* cycles <n> <initialise 0|1>: n times instantiate, (setupExperiment, enter/exitInitializationMode,)
   fmi2GetFMUstate and fmi2FreeInstance with the state never freed: "cycles <n> ok <GetFMUstate OK>
   first_failure <cycle or -1> <its status>"; then a good instance runs 10 steps */
static int run_cycles(Fmu *f, long n, int initialise)
{
    long ok = 0, first = -1;
    int first_status = 0;
    for (long k = 0; k < n; ++k) {
        fmi2Component c = f->fmi2Instantiate("cycle", fmi2CoSimulation, f->guid, f->resources, &callbacks,
                                             fmi2False, logging_on);
        if (!c) {
            printf("instance cycle NULL %ld\n", k);
            return 4;
        }
        if (initialise)
            init(f, c, 0);
        fmi2FMUstate state = NULL;
        fmi2Status s = f->fmi2GetFMUstate(c, &state);
        if (s == fmi2OK && state)
            ++ok;
        else if (first < 0) {
            first = k;
            first_status = (int)s;
        }
        f->fmi2FreeInstance(c); /* its state is never freed by the host: it goes with the instance */
    }
    printf("cycles %ld ok %ld first_failure %ld %d\n", n, ok, first, first_status);
    fflush(stdout);
    fmi2Component good = instantiate(f, "good");
    if (!good)
        return 4;
    run_rest(f, good, "good", 0);
    return 0;
}

/* phase_state <instantiated|initializing> <memory|serialized>: first "direct", an instance run 10
   steps as usual (instantiate, initialise); then "probe": a state taken right after instantiate
   (or in initialisation mode, after setupExperiment and enterInitializationMode), kept as it is or
   serialized (and deserialized when it is set); the instance initialised, 5 steps ("stepped"), the
   state set ("taken"); then ("after_set") a step, the calls that are left of initialisation
   (setupExperiment and enterInitializationMode where the state is from before them,
   exitInitializationMode), and 10 steps from t = 0 ("probe") */
static int run_phase_state(Fmu *f, const char *when, const char *via)
{
    int initializing = strcmp(when, "initializing") == 0, serialized = strcmp(via, "serialized") == 0;
    if ((!initializing && strcmp(when, "instantiated") != 0) || (!serialized && strcmp(via, "memory") != 0))
        return 2;
    fmi2Component direct = instantiate(f, "direct");
    if (!direct)
        return 4;
    run_rest(f, direct, "direct", 0);
    fmi2Component c = instantiate(f, "probe");
    if (!c)
        return 4;
    if (initializing) {
        life("fmi2SetupExperiment", f->fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        life("fmi2EnterInitializationMode", f->fmi2EnterInitializationMode(c));
    }
    fmi2FMUstate state = NULL;
    fmi2Byte *bytes = NULL;
    size_t size = 0;
    if (serialized) {
        size = valid_state(f, c, &bytes);
        status_at("valid_state", size ? fmi2OK : fmi2Error, "taken");
    } else {
        status_at("fmi2GetFMUstate", f->fmi2GetFMUstate(c, &state), "taken");
    }
    if (initializing)
        life("fmi2ExitInitializationMode", f->fmi2ExitInitializationMode(c));
    else
        init(f, c, 0);
    steps(f, c, 0, 5, 0);
    print_outputs(f, c, "stepped");
    if (serialized) {
        status_at("fmi2DeSerializeFMUstate", f->fmi2DeSerializeFMUstate(c, bytes, size, &state), "taken");
        free(bytes);
    }
    status_at("fmi2SetFMUstate", f->fmi2SetFMUstate(c, state), "taken");
    status_at("fmi2DoStep", f->fmi2DoStep(c, 0.0, H, fmi2True), "after_set");
    if (!initializing) {
        status_at("fmi2SetupExperiment", f->fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0),
                  "after_set");
        status_at("fmi2EnterInitializationMode", f->fmi2EnterInitializationMode(c), "after_set");
    }
    status_at("fmi2ExitInitializationMode", f->fmi2ExitInitializationMode(c), "after_set");
    steps(f, c, 0, 10, 0);
    print_outputs(f, c, "probe");
    status_at("fmi2FreeFMUstate", f->fmi2FreeFMUstate(c, &state), "taken");
    finish(f, c);
    return 0;
}

/* -- case null ---------------------------------------------------------------------------------- */

/* <function> called with a NULL instance and otherwise valid arguments; -1: no such function name,
   -2: fmi2FreeInstance (void).  state: a live instance's state, or NULL. */
static int call_null(Fmu *f, const char *fn, fmi2FMUstate state)
{
    fmi2ValueReference vr[1] = {f->out[0]};
    fmi2Real r[1] = {0}, dv[1] = {1.0};
    fmi2Integer i[1] = {0}, order[1] = {1};
    fmi2Boolean b[1] = {0};
    fmi2String s[1] = {""};
    fmi2FMUstate st = state;
    size_t size = 0;
    fmi2Byte buffer[64] = {0};
    fmi2Status sv = fmi2OK;
    fmi2Real rv = 0;
    fmi2Integer iv = 0;
    fmi2Boolean bv = 0;
    fmi2String strv = NULL;
    const fmi2String categories[1] = {"logAll"};
#define IS(name) (strcmp(fn, #name) == 0)
    if (IS(fmi2FreeInstance)) {
        f->fmi2FreeInstance(NULL);
        return -2;
    }
    if (IS(fmi2SetDebugLogging)) return f->fmi2SetDebugLogging(NULL, fmi2True, 1, categories);
    if (IS(fmi2SetupExperiment)) return f->fmi2SetupExperiment(NULL, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (IS(fmi2EnterInitializationMode)) return f->fmi2EnterInitializationMode(NULL);
    if (IS(fmi2ExitInitializationMode)) return f->fmi2ExitInitializationMode(NULL);
    if (IS(fmi2Terminate)) return f->fmi2Terminate(NULL);
    if (IS(fmi2Reset)) return f->fmi2Reset(NULL);
    if (IS(fmi2GetReal)) return f->fmi2GetReal(NULL, vr, 1, r);
    if (IS(fmi2GetInteger)) return f->fmi2GetInteger(NULL, vr, 1, i);
    if (IS(fmi2GetBoolean)) return f->fmi2GetBoolean(NULL, vr, 1, b);
    if (IS(fmi2GetString)) return f->fmi2GetString(NULL, vr, 1, s);
    if (IS(fmi2SetReal)) return f->fmi2SetReal(NULL, vr, 1, r);
    if (IS(fmi2SetInteger)) return f->fmi2SetInteger(NULL, vr, 1, i);
    if (IS(fmi2SetBoolean)) return f->fmi2SetBoolean(NULL, vr, 1, b);
    if (IS(fmi2SetString)) return f->fmi2SetString(NULL, vr, 1, s);
    if (IS(fmi2GetFMUstate)) return f->fmi2GetFMUstate(NULL, &st);
    if (IS(fmi2SetFMUstate)) return f->fmi2SetFMUstate(NULL, st);
    if (IS(fmi2FreeFMUstate)) {
        fmi2FMUstate none = NULL;
        return f->fmi2FreeFMUstate(NULL, &none);
    }
    if (IS(fmi2SerializedFMUstateSize)) return f->fmi2SerializedFMUstateSize(NULL, st, &size);
    if (IS(fmi2SerializeFMUstate)) return f->fmi2SerializeFMUstate(NULL, st, buffer, sizeof buffer);
    if (IS(fmi2DeSerializeFMUstate)) return f->fmi2DeSerializeFMUstate(NULL, buffer, sizeof buffer, &st);
    if (IS(fmi2GetDirectionalDerivative)) return f->fmi2GetDirectionalDerivative(NULL, vr, 1, vr, 1, dv, r);
    if (IS(fmi2SetRealInputDerivatives)) return f->fmi2SetRealInputDerivatives(NULL, vr, 1, order, r);
    if (IS(fmi2GetRealOutputDerivatives)) return f->fmi2GetRealOutputDerivatives(NULL, vr, 1, order, r);
    if (IS(fmi2DoStep)) return f->fmi2DoStep(NULL, 0.0, H, fmi2True);
    if (IS(fmi2CancelStep)) return f->fmi2CancelStep(NULL);
    if (IS(fmi2GetStatus)) return f->fmi2GetStatus(NULL, fmi2DoStepStatus, &sv);
    if (IS(fmi2GetRealStatus)) return f->fmi2GetRealStatus(NULL, fmi2LastSuccessfulTime, &rv);
    if (IS(fmi2GetIntegerStatus)) return f->fmi2GetIntegerStatus(NULL, fmi2DoStepStatus, &iv);
    if (IS(fmi2GetBooleanStatus)) return f->fmi2GetBooleanStatus(NULL, fmi2Terminated, &bv);
    if (IS(fmi2GetStringStatus)) return f->fmi2GetStringStatus(NULL, fmi2PendingStatus, &strv);
    return -1;
}

static int run_null(Fmu *f, const char *when, const char *fn)
{
    int after = strcmp(when, "after") == 0;
    fmi2Component c = NULL;
    fmi2FMUstate state = NULL;
    if (after) {
        if (!(c = instantiate(f, "probe")))
            return 4;
        init(f, c, 0);
        f->fmi2GetFMUstate(c, &state);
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
        status(fn, (fmi2Status)s);
    fflush(stdout);
    if (after) {
        if (state)
            f->fmi2FreeFMUstate(c, &state);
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
    fmi2Component c;
    fmi2Status worst;
    char outputs[MAX_VRS * 20 + 256];
} Job;

static void *job_instantiate(void *p)
{
    Job *j = (Job *)p;
    if (j->before)
        pthread_barrier_wait(j->before);
    j->c = j->f->fmi2Instantiate(j->name, fmi2CoSimulation, j->f->guid, j->f->resources, &callbacks, fmi2False,
                                 logging_on);
    j->worst = j->c ? fmi2OK : fmi2Error;
    if (j->c) /* initialised even with no steps: terminate and free are then legal */
        j->worst = worst(j->worst, init(j->f, j->c, 1));
    return NULL;
}

static void job_steps(Job *j)
{
    if (j->c && j->steps > 0 && j->worst <= fmi2Warning) {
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
    for (long k = 0; k < tries; ++k) {
        char name_a[32], name_b[32];
        snprintf(name_a, sizeof name_a, "A%ld", k);
        snprintf(name_b, sizeof name_b, "B%ld", k);
        Job jobs[2] = {{a, name_a, n, NULL, NULL, NULL, fmi2OK, ""}, {b, name_b, n, NULL, NULL, NULL, fmi2OK, ""}};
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
               jobs[0].worst == fmi2OK ? "ok" : "failed", jobs[1].worst == fmi2OK ? "ok" : "failed");
        for (int i = 0; i < 2; ++i) {
            if (jobs[i].outputs[0])
                printf("%s\n", jobs[i].outputs);
            if (jobs[i].c)
                finish(jobs[i].f, jobs[i].c); /* on the main thread, whichever thread made it */
        }
        fflush(stdout);
    }
    return 0;
}

static int run_thread_exit(Fmu *f)
{
    Job job = {f, "probe", 0, NULL, NULL, NULL, fmi2OK, ""};
    pthread_t thread;
    pthread_create(&thread, NULL, job_instantiate, &job);
    pthread_join(thread, NULL); /* that thread is gone */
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
        fprintf(stderr, "usage: %s <case> <fmu dir> <model> <guid> <out vrs> <in vrs> [case args]\n", argv[0]);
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
