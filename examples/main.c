/* A closed loop in C: the double integrator of docs/tutorial.md driven by the controller that
 * `dqverify export examples/double_integrator.toml --controller-c out/c --c-name dqv` writes.
 *
 *   cc -std=c99 -O2 -I out/c examples/main.c out/c/dqv.c -lm -o out/cart && out/cart
 *
 * The plant is integrated exactly over each sampling period (the input is held: p gains
 * v tau + a tau^2 / 2, v gains a tau). The run stops when the state is in the target box, and
 * fails when the controller answers that the state is outside the grid or the winning domain.
 */
#include <stdio.h>
#include "dqv.h"

#define TAU 0.5

static int in_target(const double x[DQV_N]) {
    return x[0] >= 8.0 && x[0] <= 9.0 && x[1] >= -0.5 && x[1] <= 0.5;
}

static int in_obstacle(const double x[DQV_N]) {
    return x[0] >= 4.0 && x[0] <= 5.0 && x[1] >= -2.0 && x[1] <= 0.8;
}

int main(void) {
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
        double a = u[0];
        x[0] += x[1] * TAU + 0.5 * a * TAU * TAU;
        x[1] += a * TAU;
    }
    printf("target not reached in 200 steps\n");
    return 1;
}
