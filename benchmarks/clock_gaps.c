/* The machine floor without Python: a busy loop that reads CLOCK_MONOTONIC and counts the
 * gaps between reads (time the thread did not run). No control loop can miss fewer ticks.
 *
 *   cc -O2 -o /tmp/clock_gaps benchmarks/clock_gaps.c && taskset -c 1 /tmp/clock_gaps 20
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static long long now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1000000000LL + t.tv_nsec;
}

int main(int argc, char **argv) {
    double seconds = argc > 1 ? atof(argv[1]) : 20.0;
    long long end = now_ns() + (long long)(seconds * 1e9), last = now_ns(), worst = 0;
    int over_200us = 0, over_500us = 0, over_1ms = 0;
    for (long long n; (n = now_ns()) < end; last = n) {
        long long gap = n - last;
        over_200us += gap > 200000;
        over_500us += gap > 500000;
        over_1ms += gap > 1000000;
        if (gap > worst) worst = gap;
    }
    printf("%.0f s: gaps > 200 us %d, > 500 us %d, > 1 ms %d, longest %.0f us\n", seconds,
           over_200us, over_500us, over_1ms, worst / 1e3);
    return 0;
}
