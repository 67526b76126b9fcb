/*
 * ServoHydraulic.fmu: the servo-hydraulic plant of the vRTHS benchmark
 * (Silva, Gomez, Maghareh, Dyke & Spencer 2020) as an FMI 2.0 co-simulation
 * FMU written in C: rths's built-in actuator model "servo-hydraulic"
 * (rths.physics.actuators), with the same exact discretisation.
 *
 *   u = gain x_sent - x,   q'' + b1 q' + b2 q = a1b0 u,
 *   F' + a3 F = q - a2 x',  m_e x'' + c_e x' + L = F,   x_m = x,
 *   c_e = 2 zeta_e sqrt(k_e m_e),  L = k_e x + f_nl,
 *   f_nl = (k_e / k) r - k_e x  (0 when specimen_stiffness k = 0).
 *
 * x_sent is the command after an extra pure delay `delay` (linear
 * interpolation of the command history, as rths's pure delay); it is a
 * first-order hold over a step, f_nl a zero-order hold from the input
 * restoring_force r at the start of the step. The LTI part is discretised at
 * step_size by the exponential of the augmented matrix, computed by the very
 * sequence of floating-point operations of rths.physics.actuators.expm
 * (compile with -ffp-contract=off so that no fused multiply-add changes it).
 *
 * Fixed step: a communication step must be a whole multiple N of step_size
 * (N internal steps with the command held). No delay compensation here.
 *
 * Build (what `rths fmus build` does):
 *   cc -std=c99 -O2 -fPIC -shared -ffp-contract=off -I<fmpy>/c-code \
 *      servohydraulic.c -o binaries/linux64/ServoHydraulic.so -lm
 */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MODEL_GUID "{6b1f4a52-8d0e-4c3b-9a57-2f1e0c9d7a31}"

/* value references (modelDescription.xml) */
enum {
    VR_COMMAND = 0,
    VR_RESTORING_FORCE,
    VR_MEASURED,
    VR_STEP_SIZE,
    VR_DELAY,
    VR_SPECIMEN_STIFFNESS,
    VR_A1B0,
    VR_B1,
    VR_B2,
    VR_A3,
    VR_A2,
    VR_M_E,
    VR_ZETA_E,
    VR_K_E,
    VR_GAIN,
    N_VARIABLES
};

static const double DEFAULTS[N_VARIABLES] = {
    0.0, 0.0, 0.0, 0.0009765625, 0.0, 0.0,
    2.1283e13, 425.0, 9.9976e4, 3.3, 4.2297e6, 29.13, 0.0097, 1190e3, 1.0261,
};

static const char *NAMES[N_VARIABLES] = {
    "command", "restoring_force", "measured_displacement", "step_size", "delay",
    "specimen_stiffness", "a1b0", "b1", "b2", "a3", "a2", "m_e", "zeta_e", "k_e", "gain",
};

#define N 5          /* plant order */
#define NA (N + 3)   /* augmented: w, phi, ramp of w */
#define STEP_TOLERANCE 1e-6

typedef enum { INSTANTIATED, INITIALISATION, STEPPING, TERMINATED, FAILED } Phase;

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    fmi2Boolean logging;
    Phase phase;
    double v[N_VARIABLES];
    /* packed plant */
    double dt, tau, inv_k;
    double phi[N][N], gw[N], gf[N], gd[N];
    /* state */
    double z[N], w_prev;
    double *sent;
    long length, count;
} Instance;

static void logf_(Instance *m, fmi2Status status, const char *category, const char *fmt, ...) {
    char buffer[512];
    va_list ap;
    if (m->cb.logger == NULL) return;
    if (status == fmi2OK && !m->logging) return;
    va_start(ap, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, ap);
    va_end(ap);
    /* the message is passed as an argument: it may contain '%' */
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, "%s", buffer);
}

static fmi2Status fail(Instance *m, const char *fmt, const char *what, double value) {
    char buffer[400];
    snprintf(buffer, sizeof buffer, fmt, what, value);
    logf_(m, fmi2Error, "logStatusError", "%s", buffer);
    return fmi2Error;
}

/* --- the discretisation: rths.physics.actuators.expm / plant_discrete, op for op */
static void expm(double M[NA][NA], double out[NA][NA]) {
    double m[NA][NA], term[NA][NA], next[NA][NA];
    double norm = 0.0, scale;
    int squarings = 0, i, j, p, k;
    for (i = 0; i < NA; i++) {
        double row = 0.0;
        for (j = 0; j < NA; j++) row += fabs(M[i][j]);
        if (i == 0 || row > norm) norm = row;
    }
    while (norm > 0.5) {
        norm *= 0.5;
        squarings++;
    }
    scale = ldexp(1.0, -squarings);
    for (i = 0; i < NA; i++)
        for (j = 0; j < NA; j++) {
            m[i][j] = M[i][j] * scale;
            out[i][j] = (i == j) ? 1.0 : 0.0;
            term[i][j] = out[i][j];
        }
    for (k = 1; k < 19; k++) {
        for (i = 0; i < NA; i++)
            for (j = 0; j < NA; j++) {
                double acc = 0.0;
                for (p = 0; p < NA; p++) acc += term[i][p] * m[p][j];
                next[i][j] = acc / k;
            }
        for (i = 0; i < NA; i++)
            for (j = 0; j < NA; j++) {
                term[i][j] = next[i][j];
                out[i][j] = out[i][j] + term[i][j];
            }
    }
    for (k = 0; k < squarings; k++) {
        for (i = 0; i < NA; i++)
            for (j = 0; j < NA; j++) {
                double acc = 0.0;
                for (p = 0; p < NA; p++) acc += out[i][p] * out[p][j];
                next[i][j] = acc;
            }
        memcpy(out, next, sizeof next);
    }
}

static void pack(Instance *m) {
    const double *v = m->v;
    double w0 = sqrt(v[VR_B2]);
    double we2 = v[VR_K_E] / v[VR_M_E];
    double ce_over_m = 2.0 * v[VR_ZETA_E] * sqrt(we2);
    double hu = v[VR_A1B0] / (v[VR_K_E] * w0 * w0);
    double A[N][N] = {
        {0.0, w0, 0.0, 0.0, 0.0},
        {-we2 / w0, -ce_over_m, we2 / w0, 0.0, 0.0},
        {0.0, -v[VR_A2] / v[VR_K_E] * w0, -v[VR_A3], w0, 0.0},
        {0.0, 0.0, 0.0, 0.0, w0},
        {-hu, 0.0, 0.0, -v[VR_B2] / w0, -v[VR_B1]},
    };
    double b_w[N] = {0.0, 0.0, 0.0, 0.0, hu * v[VR_GAIN]};
    double b_f[N] = {0.0, -we2 / w0, 0.0, 0.0, 0.0};
    double M[NA][NA], E[NA][NA];
    double dt = v[VR_STEP_SIZE];
    int i, j;
    memset(M, 0, sizeof M);
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) M[i][j] = A[i][j] * dt;
        M[i][N] = b_w[i] * dt;
        M[i][N + 1] = b_f[i] * dt;
    }
    M[N][N + 2] = 1.0;
    expm(M, E);
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) m->phi[i][j] = E[i][j];
        m->gw[i] = E[i][N];
        m->gf[i] = E[i][N + 1];
        m->gd[i] = E[i][N + 2];
    }
    m->dt = dt;
    m->tau = v[VR_DELAY];
    m->inv_k = v[VR_SPECIMEN_STIFFNESS] > 0.0 ? 1.0 / v[VR_SPECIMEN_STIFFNESS] : 0.0;
}

/* --- one step: rths.physics.actuators.actuator_step (no compensation) */
static double step(Instance *m, double command, double force) {
    long newest = m->count, j, k;
    double s, frac, x1, delayed;
    m->sent[newest % m->length] = command;
    m->count++;
    s = m->tau / m->dt;
    k = (long)floor(s);
    frac = s - (double)k;
    j = newest - k;
    x1 = j >= 0 ? m->sent[j % m->length] : 0.0;
    if (frac == 0.0) {
        delayed = x1;
    } else {
        double x0 = j - 1 >= 0 ? m->sent[(j - 1) % m->length] : 0.0;
        delayed = (1.0 - frac) * x1 + frac * x0;
    }
    if (newest >= 1) {
        double z[N], phi, dw;
        int i;
        memcpy(z, m->z, sizeof z);
        phi = m->inv_k != 0.0 ? force * m->inv_k - z[0] : 0.0;
        dw = delayed - m->w_prev;
        for (i = 0; i < N; i++) {
            m->z[i] = m->phi[i][0] * z[0] + m->phi[i][1] * z[1] + m->phi[i][2] * z[2] +
                      m->phi[i][3] * z[3] + m->phi[i][4] * z[4] + m->gw[i] * m->w_prev +
                      m->gf[i] * phi + m->gd[i] * dw;
        }
    }
    m->w_prev = delayed;
    return m->z[0];
}

static fmi2Status check_parameters(Instance *m) {
    const double *v = m->v;
    int i;
    if (!(isfinite(v[VR_STEP_SIZE]) && v[VR_STEP_SIZE] > 0.0))
        return fail(m, "%s must be finite and > 0, got %.17g", "step_size", v[VR_STEP_SIZE]);
    if (!(isfinite(v[VR_DELAY]) && v[VR_DELAY] >= 0.0))
        return fail(m, "%s must be finite and >= 0, got %.17g", "delay", v[VR_DELAY]);
    if (!(isfinite(v[VR_SPECIMEN_STIFFNESS]) && v[VR_SPECIMEN_STIFFNESS] >= 0.0))
        return fail(m, "%s must be finite and >= 0, got %.17g", "specimen_stiffness",
                    v[VR_SPECIMEN_STIFFNESS]);
    for (i = VR_A1B0; i <= VR_GAIN; i++) {
        int zero_ok = (i == VR_A2 || i == VR_ZETA_E);
        if (!isfinite(v[i]) || v[i] < 0.0 || (!zero_ok && v[i] == 0.0))
            return fail(m, zero_ok ? "%s must be finite and >= 0, got %.17g"
                                   : "%s must be finite and > 0, got %.17g",
                        NAMES[i], v[i]);
    }
    if (v[VR_DELAY] / v[VR_STEP_SIZE] > 1e8)
        return fail(m, "%s is too long for the command history: %.17g s", "delay", v[VR_DELAY]);
    return fmi2OK;
}

static void reset_values(Instance *m) {
    memcpy(m->v, DEFAULTS, sizeof m->v);
    free(m->sent);
    m->sent = NULL;
    memset(m->z, 0, sizeof m->z);
    m->w_prev = 0.0;
    m->count = 0;
    m->phase = INSTANTIATED;
}

/* --- FMI 2.0 */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance *m;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    m = (Instance *)calloc(1, sizeof(Instance));
    if (m == NULL) return NULL;
    m->cb = *functions;
    m->name = (char *)malloc(strlen(instanceName ? instanceName : "") + 1);
    if (m->name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->name, instanceName ? instanceName : "");
    m->logging = loggingOn;
    if (fmuType != fmi2CoSimulation) {
        logf_(m, fmi2Error, "logStatusError", "ServoHydraulic is a co-simulation FMU only");
        free(m->name);
        free(m);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        logf_(m, fmi2Error, "logStatusError", "wrong GUID %s, expected %s",
              fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        free(m->name);
        free(m);
        return NULL;
    }
    reset_values(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *m = (Instance *)c;
    if (m == NULL) return;
    free(m->sent);
    free(m->name);
    free(m);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[]) {
    (void)n;
    (void)categories;
    ((Instance *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (startTime != 0.0) {
        Instance *m = (Instance *)c;
        logf_(m, fmi2Error, "logStatusError", "the start time must be 0 (the plant starts at rest)");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Instance *)c)->phase = INITIALISATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *m = (Instance *)c;
    fmi2Status status = check_parameters(m);
    if (status != fmi2OK) {
        m->phase = FAILED;
        return status;
    }
    pack(m);
    m->length = (long)floor(m->tau / m->dt) + 3;
    free(m->sent);
    m->sent = (double *)calloc((size_t)m->length, sizeof(double));
    if (m->sent == NULL) {
        logf_(m, fmi2Fatal, "logStatusFatal", "out of memory");
        m->phase = FAILED;
        return fmi2Fatal;
    }
    memset(m->z, 0, sizeof m->z);
    m->w_prev = 0.0;
    m->count = 0;
    /* t_0: the structure is at rest, the command history starts with 0 */
    m->v[VR_MEASURED] = step(m, 0.0, 0.0);
    m->phase = STEPPING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    reset_values((Instance *)c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) return fail(m, "%s %.0f", "no Real variable with value reference", (double)vr[i]);
        value[i] = m->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *m = (Instance *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= N_VARIABLES || r == VR_MEASURED)
            return fail(m, "%s %.0f", "cannot set the variable with value reference", (double)r);
        if (r > VR_MEASURED && !(m->phase == INSTANTIATED || m->phase == INITIALISATION))
            return fail(m, "%s can only be set before initialisation ends (%g)", NAMES[r], value[i]);
        m->v[r] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no Integer variable", (double)vr[0]);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no Boolean variable", (double)vr[0]);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no String variable", (double)vr[0]);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no Integer variable", (double)vr[0]);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no Boolean variable", (double)vr[0]);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : fail((Instance *)c, "%s %.0f", "no String variable", (double)vr[0]);
}

static fmi2Status unsupported(fmi2Component c, const char *what) {
    logf_((Instance *)c, fmi2Error, "logStatusError", "%s is not supported", what);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s;
    (void)b;
    (void)n;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *m = (Instance *)c;
    double command = m->v[VR_COMMAND], force = m->v[VR_RESTORING_FORCE], ratio, measured = 0.0;
    long n, i;
    (void)noSetPrior;
    if (m->phase != STEPPING) {
        logf_(m, fmi2Error, "logStatusError", "fmi2DoStep at t = %.17g: not initialised", t);
        return fmi2Error;
    }
    ratio = h / m->dt;
    n = (long)floor(ratio + 0.5);
    if (n < 1 || fabs(ratio - (double)n) > STEP_TOLERANCE * (double)n) {
        logf_(m, fmi2Error, "logStatusError",
              "fmi2DoStep at t = %.17g: the communication step %.17g s is not a whole multiple "
              "of step_size = %.17g s",
              t, h, m->dt);
        return fmi2Error;
    }
    if (!isfinite(command) || !isfinite(force)) {
        logf_(m, fmi2Error, "logStatusError", "fmi2DoStep at t = %.17g: input %s is not finite",
              t, isfinite(command) ? "restoring_force" : "command");
        return fmi2Error;
    }
    for (i = 0; i < n; i++) measured = step(m, command, force);
    if (!isfinite(measured)) {
        logf_(m, fmi2Error, "logStatusError",
              "fmi2DoStep at t = %.17g: measured_displacement diverged", t);
        return fmi2Error;
    }
    m->v[VR_MEASURED] = measured;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
