/* A closed loop in C: the double integrator of docs/tutorial.md driven by the controller that
 * `dqverify export examples/double_integrator.toml --controller-c out/c --c-name dqv` writes
 * (add --compress for the decision tree, --monitor for the runtime monitor).
 *
 *   cc -std=c99 -O2 -I out/c examples/main.c out/c/dqv.c -lm -o out/cart && out/cart
 *   (with --monitor: add out/c/dqv_monitor.c)
 *
 * The plant is integrated exactly over each sampling period (the input is held: p gains
 * v tau + a tau^2 / 2, v gains a tau). The run stops when the state is in the target box, and
 * fails when the controller answers that the state is outside the grid or the winning domain.
 * With the monitor, a second run is pushed off its model (the state moved by a metre after
 * one step): the monitor must answer DQV_OFF_MODEL and call the fallback, which stops the
 * cart. Last, the time of dqv_step on this host (and its cycles on x86).
 */
#include <stdio.h>
#include <time.h>
#include "dqv.h"

#if defined(__x86_64__) || defined(__i386__)
static unsigned long long cycles(void) {
    unsigned int lo, hi;
    __asm__ __volatile__("rdtsc" : "=a"(lo), "=d"(hi));
    return ((unsigned long long)hi << 32) | lo;
}
#define HAVE_CYCLES 1
#else
#define HAVE_CYCLES 0
#endif

#define TAU 0.5

static int in_target(const double x[DQV_N]) {
    return x[0] >= 8.0 && x[0] <= 9.0 && x[1] >= -0.5 && x[1] <= 0.5;
}

static int in_obstacle(const double x[DQV_N]) {
    return x[0] >= 4.0 && x[0] <= 5.0 && x[1] >= -2.0 && x[1] <= 0.8;
}

static void plant(double x[DQV_N], const double u[DQV_NU]) {
    double a = u[0];
    x[0] += x[1] * TAU + 0.5 * a * TAU * TAU;
    x[1] += a * TAU;
}

/* the fallback hook: a safe stop (full braking), counted */
static int fallbacks, last_status;
static void safe_stop(const double x[DQV_N], double u[DQV_NU], int status, void *ctx) {
    (void)ctx;
    ++fallbacks;
    last_status = status;
    u[0] = x[1] > 0 ? -1.0 : 1.0;
}

static int closed_loop(void) {
    double x[DQV_N] = {1.0, 0.0};
    double u[DQV_NU];
    dqv_state s;
    dqv_reset(&s);
    for (int k = 0; k < 200; k++) {
        if (in_target(x)) {
            printf("target reached after %d steps at p = %.3f, v = %.3f\n", k, x[0], x[1]);
            return 0;
        }
        if (in_obstacle(x)) {
            printf("in the obstacle at step %d\n", k);
            return 1;
        }
        int status = dqv_step(&s, x, u);
        if (status != DQV_OK) {
            printf("the controller answered %d at step %d (p = %.3f, v = %.3f)\n", status, k,
                   x[0], x[1]);
            return 1;
        }
        plant(x, u);
    }
    printf("target not reached in 200 steps\n");
    return 1;
}

#if DQV_MONITOR
static int off_model(void) {
    double x[DQV_N] = {1.0, 0.0};
    double u[DQV_NU];
    dqv_state s;
    dqv_reset(&s);
    if (dqv_step(&s, x, u) != DQV_OK) return 1;
    plant(x, u);
    x[0] += 1.0; /* the injected fault: a metre the model does not know */
    int before = fallbacks;
    int status = dqv_step(&s, x, u);
    if (status != DQV_OFF_MODEL || fallbacks != before + 1 || last_status != DQV_OFF_MODEL) {
        printf("the monitor did not fire on an off-model state (answered %d)\n", status);
        return 1;
    }
    printf("monitor fired on the off-model state p = %.3f, v = %.3f: fallback u = %.1f\n",
           x[0], x[1], u[0]);
    return 0;
}
#endif

static void timing(void) {
    enum { CALLS = 200000 };
    double x[DQV_N] = {1.0, 0.0};
    double u[DQV_NU];
    volatile double sink = 0.0;
    dqv_state s;
    clock_t t0 = clock();
#if HAVE_CYCLES
    unsigned long long c0 = cycles();
#endif
    for (int k = 0; k < CALLS; k++) {
        dqv_reset(&s);
        x[0] = 1.0 + (k % 64) * 0.01;
        dqv_step(&s, x, u);
        sink += u[0];
    }
#if HAVE_CYCLES
    unsigned long long c1 = cycles();
#endif
    double ns = 1e9 * (double)(clock() - t0) / CLOCKS_PER_SEC / CALLS;
    printf("dqv_step: %.0f ns per call", ns);
#if HAVE_CYCLES
    printf(", %.0f cycles (rdtsc)", (double)(c1 - c0) / CALLS);
#endif
    printf(" (monitor %s)\n", DQV_MONITOR ? "on" : "off");
    (void)sink;
}

int main(void) {
    dqv_set_fallback(safe_stop, NULL);
    if (closed_loop() != 0) return 1;
    if (fallbacks != 0) {
        printf("the fallback was called on the nominal run\n");
        return 1;
    }
#if DQV_MONITOR
    if (off_model() != 0) return 1;
#endif
    timing();
    return 0;
}
