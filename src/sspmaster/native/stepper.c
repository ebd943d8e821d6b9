/*
 * stepper.c: the master's Jacobi step in C, serial or on a team of threads.
 *
 * The Python master (cosim/stepper.py) describes each FMI 2.0 component once: its instance, its
 * fmi2DoStep, and its batched fmi2Set<Type> / fmi2Get<Type> calls (function, value references,
 * count, a pointer into the master's typed value stores).  One call of sm_step then does what the
 * Python loop did with twelve ctypes calls for four components: for each unit, set its inputs
 * from the stores, fmi2DoStep(t, h), get its outputs into the stores.  (Every unit reads only its
 * own input slots and writes only its own output slots, which the master's transfers fill before
 * and read after the step: doing set-step-get unit by unit is the same Jacobi step as all sets,
 * then all steps, then all gets.)
 *
 * A status above fmi2Warning is recorded in the unit (phase, op, status) and the Python side turns
 * it into the error (or terminate request) the Python path raises: a failing set or get, or an
 * fmi2Error / fmi2Fatal from doStep, ends that unit's work and the step; an fmi2Discard from
 * doStep (maybe a terminate request) still reads the unit's outputs, and the others go on.
 *
 * sm_team_*: the same step with the units spread over lanes: lane 0 is the caller's thread, lanes
 * 1..n-1 are worker threads that wait for a step by spinning for a while, then on a futex.  The
 * master puts a unit on a worker lane only where its FMU does not share a lock with the others
 * (an FMU with an interpreter of its own); units that share the host's interpreter stay on lane 0.
 * Results do not depend on the lanes: every unit does the same calls on the same values.  A team
 * is never freed: its threads may have called interpreters in other link namespaces, and must not
 * exit (the master keeps idle teams for later runs).
 *
 * Compiled by the master on first use (cc -shared -fPIC -O2 -pthread); no FMI header needed.
 */
#define _GNU_SOURCE
#include <limits.h>
#include <linux/futex.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

typedef int (*sm_transfer_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*sm_do_step_fn)(void *, double, double, int);

typedef struct {
    void *fn;                /* fmi2Set<Type> or fmi2Get<Type> */
    const unsigned int *vr;  /* value references */
    size_t n;
    void *values;            /* into the master's store */
} sm_op;

typedef struct {
    void *component;
    void *do_step;
    int (*enter)(void);   /* around a unit's calls: its interpreter's lock (its protocol's enter, */
    void (*leave)(int);   /* and leave: interpreters.py); the host's for an FMU that has none of its own */
    sm_op *set;
    int n_set;
    sm_op *get;
    int n_get;
    int lane;
    /* the last step's outcome */
    int phase; /* 0 ok; 1 a set failed; 2 doStep returned > fmi2Warning; 3 a get failed */
    int op;    /* the failing set or get */
    int status;
    int64_t ns;    /* time spent in this unit's calls in the last step (when timed) */
    int64_t spent; /* and in all timed steps so far */
} sm_unit;

typedef struct sm_team sm_team;

/* One step's whole work, described once: the links copied before it (Real to Real, where the master
   has nothing else to do between its transfers and the FMUs' inputs), the units, the time. */
typedef struct {
    sm_unit *units;
    int n;
    int timed;
    double t, h;
    double *real;        /* the Real store */
    long n_real;         /* its size (the finiteness check) */
    const int64_t *src;  /* links: real[dst[i]] = real[src[i]] */
    const int64_t *dst;
    long n_links;
    sm_team *team;      /* NULL: serial */
} sm_plan;

int sm_team_step(sm_team *T, sm_unit *u, int n, double t, double h, int timed);

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* One unit's part of the step; 1 if the step must end (an error), else 0. */
static int run_unit(sm_unit *u, double t, double h, int timed)
{
    int64_t start = timed ? now_ns() : 0;
    int token = u->enter ? u->enter() : -1;
    int stop = 0;
    for (int i = 0; i < u->n_set && !stop; ++i) {
        sm_op *o = &u->set[i];
        int s = ((sm_transfer_fn)o->fn)(u->component, o->vr, o->n, o->values);
        if (s > 1) {
            u->phase = 1, u->op = i, u->status = s, stop = 1;
        }
    }
    if (!stop) {
        int s = ((sm_do_step_fn)u->do_step)(u->component, t, h, 1);
        if (s > 1) {
            u->phase = 2, u->status = s;
            stop = s != 2; /* a discard may be a terminate request: the outputs are still read */
        }
    }
    for (int i = 0; i < u->n_get && !stop; ++i) {
        sm_op *o = &u->get[i];
        int s = ((sm_transfer_fn)o->fn)(u->component, o->vr, o->n, o->values);
        if (s > 1) {
            if (!u->phase)
                u->phase = 3, u->op = i, u->status = s;
            stop = 1;
        }
    }
    if (u->enter)
        u->leave(token);
    if (timed) {
        u->ns = now_ns() - start;
        u->spent += u->ns;
    }
    return stop;
}

static void clear(sm_unit *u, int n)
{
    for (int i = 0; i < n; ++i)
        u[i].phase = u[i].op = u[i].status = 0;
}

static int any_failed(const sm_unit *u, int n)
{
    for (int i = 0; i < n; ++i)
        if (u[i].phase)
            return 1;
    return 0;
}

/* The serial step: 0 if every call returned fmi2OK or fmi2Warning, else 1 (see the units). */
int sm_step(sm_unit *u, int n, double t, double h, int timed)
{
    clear(u, n);
    for (int i = 0; i < n; ++i)
        if (run_unit(&u[i], t, h, timed))
            break;
    return any_failed(u, n);
}

/* The plan's step: 0 when every call returned fmi2OK or fmi2Warning and every Real value is finite;
   bit 1: a call failed (see the units); bit 2: a Real value is NaN or infinite after the step. */
int sm_run(sm_plan *p)
{
    double *real = p->real;
    for (long i = 0; i < p->n_links; ++i)
        real[p->dst[i]] = real[p->src[i]];
    int failed = p->team ? sm_team_step(p->team, p->units, p->n, p->t, p->h, p->timed)
                         : sm_step(p->units, p->n, p->t, p->h, p->timed);
    double sum = 0.0;
    for (long i = 0; i < p->n_real; ++i)
        sum += real[i] * 0.0; /* NaN for a NaN or an infinity, else 0 */
    return failed | (sum == 0.0 ? 0 : 2);
}

/* -- the team ---------------------------------------------------------------------------------- */

struct lane {
    sm_team *team;
    int index;
};

struct sm_team {
    int n_lanes;
    int64_t spin_ns;
    pthread_t *threads;
    struct lane *lanes;
    /* the step in progress */
    sm_unit *units;
    int n_units;
    double t, h;
    int timed;
    atomic_int stop;          /* a unit failed with an error: lanes do not start further units */
    atomic_uint generation;   /* bumped by the caller to start a step (or to quit) */
    atomic_int quit;
    atomic_int sleepers;      /* workers waiting on generation's futex */
    atomic_int remaining;     /* worker lanes still in this step */
    atomic_int caller_asleep; /* the caller waits on remaining's futex */
};

static inline void relax(void)
{
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

static long futex(void *addr, int op, int value)
{
    return syscall(SYS_futex, addr, op, value, NULL, NULL, 0);
}

static void run_lane(sm_team *T, int lane)
{
    for (int i = 0; i < T->n_units; ++i) {
        sm_unit *u = &T->units[i];
        if (u->lane != lane)
            continue;
        if (atomic_load_explicit(&T->stop, memory_order_relaxed))
            break;
        if (run_unit(u, T->t, T->h, T->timed))
            atomic_store(&T->stop, 1);
    }
}

static void *worker(void *arg)
{
    struct lane *me = (struct lane *)arg;
    sm_team *T = me->team;
    unsigned seen = 0;
    for (;;) {
        unsigned g = atomic_load(&T->generation);
        if (g == seen) {
            int64_t start = now_ns();
            while ((g = atomic_load(&T->generation)) == seen && now_ns() - start < T->spin_ns)
                relax();
            while ((g = atomic_load(&T->generation)) == seen) {
                atomic_fetch_add(&T->sleepers, 1);
                futex(&T->generation, FUTEX_WAIT_PRIVATE, (int)seen);
                atomic_fetch_sub(&T->sleepers, 1);
            }
        }
        seen = g;
        if (atomic_load(&T->quit))
            return NULL;
        run_lane(T, me->index);
        if (atomic_fetch_sub(&T->remaining, 1) == 1 && atomic_load(&T->caller_asleep))
            futex(&T->remaining, FUTEX_WAKE_PRIVATE, 1);
    }
}

/* A team of n_lanes lanes (n_lanes - 1 worker threads); NULL if a thread cannot be started. */
sm_team *sm_team_new(int n_lanes, double spin_seconds)
{
    sm_team *T = (sm_team *)calloc(1, sizeof *T);
    if (!T)
        return NULL;
    T->n_lanes = n_lanes < 1 ? 1 : n_lanes;
    T->spin_ns = (int64_t)(spin_seconds * 1e9);
    T->threads = (pthread_t *)calloc((size_t)T->n_lanes, sizeof *T->threads);
    T->lanes = (struct lane *)calloc((size_t)T->n_lanes, sizeof *T->lanes);
    if (!T->threads || !T->lanes) {
        free(T->threads), free(T->lanes), free(T);
        return NULL;
    }
    for (int i = 1; i < T->n_lanes; ++i) {
        T->lanes[i].team = T;
        T->lanes[i].index = i;
        if (pthread_create(&T->threads[i], NULL, worker, &T->lanes[i]) != 0) {
            T->n_lanes = i; /* stop the ones started */
            atomic_store(&T->quit, 1);
            atomic_fetch_add(&T->generation, 1);
            futex(&T->generation, FUTEX_WAKE_PRIVATE, INT_MAX);
            for (int j = 1; j < i; ++j)
                pthread_join(T->threads[j], NULL);
            free(T->threads), free(T->lanes), free(T);
            return NULL;
        }
    }
    return T;
}

/* The step with every unit on its lane; returns as sm_step. */
int sm_team_step(sm_team *T, sm_unit *u, int n, double t, double h, int timed)
{
    clear(u, n);
    T->units = u, T->n_units = n, T->t = t, T->h = h, T->timed = timed;
    atomic_store(&T->stop, 0);
    atomic_store(&T->remaining, T->n_lanes - 1);
    atomic_fetch_add(&T->generation, 1);
    if (atomic_load(&T->sleepers))
        futex(&T->generation, FUTEX_WAKE_PRIVATE, INT_MAX);
    run_lane(T, 0);
    int64_t start = now_ns();
    int left;
    while ((left = atomic_load(&T->remaining)) != 0 && now_ns() - start < T->spin_ns)
        relax();
    while ((left = atomic_load(&T->remaining)) != 0) {
        atomic_store(&T->caller_asleep, 1);
        if (atomic_load(&T->remaining) != 0)
            futex(&T->remaining, FUTEX_WAIT_PRIVATE, left);
        atomic_store(&T->caller_asleep, 0);
    }
    return any_failed(u, n);
}
