/*
 * c_loop: the FMU's own per-step cost, with no harness around it.
 *
 * Loads an extracted FMI 2.0 Co-Simulation binary with dlopen and calls its
 * functions directly: instantiate, setup, initialise, then N times
 *     fmi2SetReal(k_in = K); fmi2DoStep(t, H); fmi2GetReal(3 outputs)
 * which is exactly what one control step of the Q-learning loop asks of the
 * FMU. Only the loop is timed, in wall time (CLOCK_MONOTONIC) and in CPU
 * time (CLOCK_PROCESS_CPUTIME_ID); the best of REPEATS runs
 * (each on a fresh instance from t = 0, so every run simulates the same
 * trajectory) is printed, with the last outputs as a sanity check.
 *
 * The FMI 2.0 types and signatures below are declared here from the
 * standard's function list (no FMI headers are needed).
 *
 * Usage: c_loop LIB.so GUID RESOURCE_URI N H K REPEATS VR_K VR_OUT1 VR_OUT2 VR_OUT3
 * Output (one line, key=value): best_s, median_s, best_cpu_s, us_per_step
 * (from best_s), the last outputs.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *Component;
typedef unsigned int ValueRef;
typedef int Status; /* 0 = fmi2OK */
typedef int Bool;

typedef struct {
    void (*logger)(void *, const char *, Status, const char *, const char *, ...);
    void *(*allocate_memory)(size_t, size_t);
    void (*free_memory)(void *);
    void (*step_finished)(void *, Status);
    void *env;
} Callbacks;

typedef Component (*InstantiateFn)(const char *, int, const char *, const char *,
                                   const Callbacks *, Bool, Bool);
typedef void (*FreeInstanceFn)(Component);
typedef Status (*SetupExperimentFn)(Component, Bool, double, double, Bool, double);
typedef Status (*ComponentFn)(Component);
typedef Status (*RealArrayFn)(Component, const ValueRef *, size_t, double *);
typedef Status (*SetRealFn)(Component, const ValueRef *, size_t, const double *);
typedef Status (*DoStepFn)(Component, double, double, Bool);

static void logger(void *env, const char *instance, Status status, const char *category,
                   const char *message, ...) {
    (void)env;
    if (status != 0)
        fprintf(stderr, "[%s] status %d %s: %s\n", instance, status, category, message);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "c_loop: symbol %s not found: %s\n", name, dlerror());
        exit(2);
    }
    return p;
}

static double clock_s(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define CHECK(call, what)                                                      \
    do {                                                                       \
        Status st_ = (call);                                                   \
        if (st_ != 0) {                                                        \
            fprintf(stderr, "c_loop: %s returned status %d\n", what, st_);     \
            exit(3);                                                           \
        }                                                                      \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 12) {
        fprintf(stderr, "usage: %s LIB GUID RESOURCE_URI N H K REPEATS VR_K VR1 VR2 VR3\n",
                argv[0]);
        return 1;
    }
    const char *lib_path = argv[1], *guid = argv[2], *resources = argv[3];
    long n = atol(argv[4]);
    double h = atof(argv[5]), k = atof(argv[6]);
    int repeats = atoi(argv[7]);
    ValueRef vr_k = (ValueRef)strtoul(argv[8], NULL, 10);
    ValueRef vr_out[3];
    for (int i = 0; i < 3; i++) vr_out[i] = (ValueRef)strtoul(argv[9 + i], NULL, 10);
    if (n <= 0 || h <= 0 || repeats <= 0) {
        fprintf(stderr, "c_loop: N, H and REPEATS must be positive\n");
        return 1;
    }

    void *lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "c_loop: dlopen failed: %s\n", dlerror());
        return 2;
    }
    InstantiateFn instantiate = (InstantiateFn)sym(lib, "fmi2Instantiate");
    FreeInstanceFn free_instance = (FreeInstanceFn)sym(lib, "fmi2FreeInstance");
    SetupExperimentFn setup = (SetupExperimentFn)sym(lib, "fmi2SetupExperiment");
    ComponentFn enter_init = (ComponentFn)sym(lib, "fmi2EnterInitializationMode");
    ComponentFn exit_init = (ComponentFn)sym(lib, "fmi2ExitInitializationMode");
    ComponentFn terminate = (ComponentFn)sym(lib, "fmi2Terminate");
    SetRealFn set_real = (SetRealFn)sym(lib, "fmi2SetReal");
    RealArrayFn get_real = (RealArrayFn)sym(lib, "fmi2GetReal");
    DoStepFn do_step = (DoStepFn)sym(lib, "fmi2DoStep");

    Callbacks cb = {logger, calloc, free, NULL, NULL};
    double *times = malloc(sizeof(double) * (size_t)repeats);
    double *cpu_times = malloc(sizeof(double) * (size_t)repeats);
    double out[3] = {0, 0, 0};
    double checksum = 0;
    for (int r = 0; r < repeats; r++) {
        Component c = instantiate("c_loop", 1 /* fmi2CoSimulation */, guid, resources, &cb, 0, 0);
        if (!c) {
            fprintf(stderr, "c_loop: fmi2Instantiate returned NULL\n");
            return 3;
        }
        CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
        CHECK(enter_init(c), "fmi2EnterInitializationMode");
        CHECK(exit_init(c), "fmi2ExitInitializationMode");
        double t = 0.0;
        checksum = 0;
        double t0 = clock_s(CLOCK_MONOTONIC), c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
        for (long i = 0; i < n; i++) {
            CHECK(set_real(c, &vr_k, 1, &k), "fmi2SetReal");
            CHECK(do_step(c, t, h, 1), "fmi2DoStep");
            CHECK(get_real(c, vr_out, 3, out), "fmi2GetReal");
            checksum += out[0];
            t = (double)(i + 1) * h;
        }
        times[r] = clock_s(CLOCK_MONOTONIC) - t0;
        cpu_times[r] = clock_s(CLOCK_PROCESS_CPUTIME_ID) - c0;
        terminate(c);
        free_instance(c);
    }
    qsort(times, (size_t)repeats, sizeof(double), cmp_double);
    qsort(cpu_times, (size_t)repeats, sizeof(double), cmp_double);
    double best = times[0], median = times[repeats / 2];
    printf("best_s=%.6f median_s=%.6f best_cpu_s=%.6f us_per_step=%.4f steps=%ld repeats=%d "
           "out0=%.12g out1=%.12g out2=%.12g mean_out0=%.12g\n",
           best, median, cpu_times[0], 1e6 * best / (double)n, n, repeats, out[0], out[1], out[2],
           checksum / (double)n);
    free(times);
    free(cpu_times);
    dlclose(lib);
    return 0;
}
