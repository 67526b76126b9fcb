/*
 * noop_fmi.c -- fmi2SetReal, fmi2GetReal and fmi2DoStep that return fmi2OK at once.
 *
 * Benchmark only (benchmarks/bench_compiled_master.py): the compiled master
 * loop calls these instead of an FMU's functions, so that what is timed is
 * the master's own work per communication step (nine indirect calls, the
 * bookkeeping, the stability checks) and nothing of any FMU.
 */
#include <stddef.h>

int fmi2SetReal(void *c, const unsigned int vr[], size_t n, const double value[])
{
    (void)c; (void)vr; (void)n; (void)value;
    return 0;
}

int fmi2GetReal(void *c, const unsigned int vr[], size_t n, double value[])
{
    (void)c; (void)vr; (void)n; (void)value;
    return 0;
}

int fmi2DoStep(void *c, double t, double h, int no_prior)
{
    (void)c; (void)t; (void)h; (void)no_prior;
    return 0;
}
