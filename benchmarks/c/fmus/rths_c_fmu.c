/*
 * rths_c_fmu.c -- C co-simulation FMUs (FMI 2.0) of rths' three substructures.
 *
 * Benchmark only (benchmarks/bench_compiled_master.py builds them): the same
 * equations as rths' pythonfmu FMUs, taken from ../rths_loop.c (the C
 * transcription of the native kernels), so that the master's own cost per
 * communication step can be measured with FMUs that cost ~nothing.
 *
 * One source, three FMUs: compile with -DRTHS_ROLE=1 (Structure), 2
 * (Actuator) or 3 (Specimen). Inputs and outputs carry the names of rths'
 * FMUs (docs/fmi.md) and mean the same; the physical parameters are NOT
 * rths' names: the FMU takes the packed coefficient tuple the kernels read
 * (rths.physics.integrators.pack, actuators.pack, boucwen.pack) as the Real
 * parameters packed_0 .. packed_{N-1} (value references 100 + k), which the
 * benchmark computes with rths' own packing functions, so both sides run on
 * the same coefficients bit for bit. The Structure also has step_size.
 *
 * Value references (see the benchmark's modelDescription.xml):
 *   Structure: 0 ground_acceleration, 1 restoring_force (inputs),
 *              2 displacement, 3 velocity, 4 acceleration (outputs), 5 step_size
 *   Actuator:  0 command (input), 1 measured_displacement (output)
 *   Specimen:  0 displacement (input), 1 restoring_force,
 *              2 hysteretic_displacement, 3 hysteretic_energy (outputs)
 *
 * Behaviour as the pythonfmu FMUs: a communication step of N whole steps is
 * N internal steps with the inputs held; the structure refuses a step whose
 * corrected acceleration is not finite (fmi2Discard, the state kept so that
 * `acceleration` shows it) and every step after a refusal until fmi2Reset.
 */

#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "../rths_loop.c"

#ifndef RTHS_ROLE
#error "compile with -DRTHS_ROLE=1 (Structure), 2 (Actuator) or 3 (Specimen)"
#endif

#define NPACKED 32
#define VR_PACKED 100
#define MAX_SUBSTEPS 1000000.0

typedef struct {
    const fmi2CallbackFunctions *cb;
    char name[64];
    double packed[NPACKED];
    double step_size;
    int failed;
    /* structure */
    double ag, r_in;
    int started;
    state_t state;
    double x_out;
    /* actuator */
    double command, measured, lag;
    double *sent;
    int64_t length, count;
    double raw[4];
    /* specimen */
    double xm_in, xm_old, z, eps, force;
} inst_t;

static void say(inst_t *c, fmi2Status status, const char *message)
{
    if (c->cb && c->cb->logger)
        c->cb->logger(c->cb->componentEnvironment, c->name, status, "error", message);
}

static void defaults(inst_t *c)
{
    for (int k = 0; k < NPACKED; k++)
        c->packed[k] = 0.0;
    c->step_size = 1.0 / 1024.0;
    c->failed = 0;
    c->ag = c->r_in = 0.0;
    c->started = 0;
    memset(&c->state, 0, sizeof c->state);
    c->x_out = 0.0;
    c->command = c->measured = c->lag = 0.0;
    free(c->sent);
    c->sent = NULL;
    c->length = c->count = 0;
    memset(c->raw, 0, sizeof c->raw);
    c->xm_in = c->xm_old = c->z = c->eps = c->force = 0.0;
}

/* ------------------------------------------------------------------ physics */

static fmi2Status initialise(inst_t *c)
{
#if RTHS_ROLE == 1
    c->started = 0;
    c->x_out = 0.0;
#elif RTHS_ROLE == 2
    const double *A = c->packed;
    c->length = (int64_t)floor(A[1] / A[2]) + 3;
    free(c->sent);
    c->sent = calloc((size_t)c->length, sizeof(double));
    if (!c->sent)
        return fmi2Fatal;
    memset(c->raw, 0, sizeof c->raw);
    c->count = 0;
    c->lag = 0.0;
    /* t_0: the structure is at rest, its history starts with the command 0 */
    c->measured = actuator_step(A, c->sent, c->length, c->raw, &c->count, &c->lag, 0.0);
#else
    c->z = c->eps = c->xm_old = 0.0;
    c->force = 0.0;
#endif
    return fmi2OK;
}

#if RTHS_ROLE == 1
static state_t corrected(inst_t *c)
{
    if (!c->started)
        return structure_start(c->packed, 0.0, 0.0, c->r_in, c->ag);
    return structure_correct(c->packed, c->state, c->r_in, c->ag);
}
#endif

static fmi2Status step(inst_t *c, double h)
{
    if (c->failed)
        return fmi2Error;
#if RTHS_ROLE == 3
    (void)h;
    const double *P = c->packed;
    double xm = c->xm_in;
    if (P[17] != 0.0 && fabs(xm - c->xm_old) > MAX_SUBSTEPS * P[16] * P[14]) {
        say(c, fmi2Error, "the displacement increment needs too many sub-steps: diverged");
        c->failed = 1;
        return fmi2Discard;
    }
    c->force = specimen_step(P, &c->z, &c->eps, c->xm_old, xm);
    c->xm_old = xm;
    return fmi2OK;
#else
    double dt = c->packed[RTHS_ROLE == 1 ? 1 : 2];
    double q = h / dt;
    int64_t n = (int64_t)llround(q);
    if (n < 1 || fabs(q - (double)n) > 1e-9 * q) {
        say(c, fmi2Error, "the communication step is not a whole multiple of step_size");
        c->failed = 1;
        return fmi2Error;
    }
#if RTHS_ROLE == 1
    for (int64_t k = 0; k < n; k++) {
        state_t s = corrected(c);
        if (!isfinite(s.a)) {
            say(c, fmi2Error, "the acceleration is not finite: the structure has diverged");
            c->failed = 1;
            return fmi2Discard;
        }
        c->state = structure_predict(c->packed, s);
        c->started = 1;
    }
    c->x_out = c->state.x;
#else
    for (int64_t k = 0; k < n; k++)
        c->measured = actuator_step(c->packed, c->sent, c->length, c->raw, &c->count, &c->lag,
                                    c->command);
#endif
    return fmi2OK;
#endif
}

static int set_one(inst_t *c, fmi2ValueReference vr, double value)
{
    if (vr >= VR_PACKED && vr < VR_PACKED + NPACKED) {
        c->packed[vr - VR_PACKED] = value;
        return 1;
    }
#if RTHS_ROLE == 1
    if (vr == 0) c->ag = value;
    else if (vr == 1) c->r_in = value;
    else if (vr == 5) c->step_size = value;
    else return 0;
#elif RTHS_ROLE == 2
    if (vr == 0) c->command = value;
    else return 0;
#else
    if (vr == 0) c->xm_in = value;
    else return 0;
#endif
    return 1;
}

static int get_one(inst_t *c, fmi2ValueReference vr, double *value)
{
    if (vr >= VR_PACKED && vr < VR_PACKED + NPACKED) {
        *value = c->packed[vr - VR_PACKED];
        return 1;
    }
#if RTHS_ROLE == 1
    if (vr == 0) *value = c->ag;
    else if (vr == 1) *value = c->r_in;
    else if (vr == 2) *value = c->x_out;
    else if (vr == 3) *value = corrected(c).v;
    else if (vr == 4) *value = corrected(c).a;
    else if (vr == 5) *value = c->step_size;
    else return 0;
#elif RTHS_ROLE == 2
    if (vr == 0) *value = c->command;
    else if (vr == 1) *value = c->measured;
    else return 0;
#else
    const double *P = c->packed;
    if (vr == 0) *value = c->xm_in;
    else if (vr == 1) *value = c->force;
    else if (vr == 2) *value = c->z * P[14];
    else if (vr == 3) {
        /* rths.physics.boucwen.hysteretic_energy */
        if (P[17] == 0.0 || P[15] == 0.0)
            *value = 0.0;
        else
            *value = (1.0 - P[0]) * P[13] * P[14] * P[14] * c->eps / P[15];
    }
    else return 0;
#endif
    return 1;
}

/* ---------------------------------------------------------------- FMI 2.0 */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging)
{
    (void)guid; (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation)
        return NULL;
    inst_t *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->cb = cb;
    strncpy(c->name, name ? name : "", sizeof c->name - 1);
    defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (!c)
        return;
    free(((inst_t *)c)->sent);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{
    (void)c; (void)tol_defined; (void)tol; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return initialise((inst_t *)c); }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c)
{
    defaults((inst_t *)c);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[])
{
    for (size_t k = 0; k < n; k++)
        if (!set_one((inst_t *)c, vr[k], value[k]))
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    for (size_t k = 0; k < n; k++)
        if (!get_one((inst_t *)c, vr[k], &value[k]))
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    (void)t; (void)no_prior;
    return step((inst_t *)c, h);
}

/* what a co-simulation FMU must export besides; none of it is supported */
#define UNSUPPORTED(args) { return fmi2Error; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) UNSUPPORTED(0)
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) UNSUPPORTED(0)
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) UNSUPPORTED(0)
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) UNSUPPORTED(0)
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) UNSUPPORTED(0)
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) UNSUPPORTED(0)
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) UNSUPPORTED(0)
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) UNSUPPORTED(0)
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) UNSUPPORTED(0)
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) UNSUPPORTED(0)
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[],
                                 size_t n) UNSUPPORTED(0)
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) UNSUPPORTED(0)
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) UNSUPPORTED(0)
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[],
                                       const fmi2Real value[]) UNSUPPORTED(0)
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[],
                                        fmi2Real value[]) UNSUPPORTED(0)
fmi2Status fmi2CancelStep(fmi2Component c) UNSUPPORTED(0)
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) UNSUPPORTED(0)
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) UNSUPPORTED(0)
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k,
                                fmi2Integer *v) UNSUPPORTED(0)
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k,
                                fmi2Boolean *v) UNSUPPORTED(0)
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k,
                               fmi2String *v) UNSUPPORTED(0)
