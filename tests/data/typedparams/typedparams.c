/*
 * TypedParams.fmu (tests only): an ideal actuator whose gain is set by a
 * parameter of every FMI type, so that a test sees that each value arrived.
 *
 *   measured_displacement = gain * command (at the end of each step),
 *   gain = scale * f32 * i8 * u8 * i16 * u16 * i32 * u32 * i64 * u64
 *          * (flip ? -1 : 1) * {1, 0.5, 2}[mode - 1] * strlen(label)
 *
 * Every parameter's start value leaves the gain at 1 (label "x"). FMI 2.0
 * (modelDescription.xml) has scale (Real), i32 (Integer), flip (Boolean),
 * mode (Enumeration) and label (String); FMI 3.0 (modelDescription3.xml,
 * compiled with -DTYPED_FMI3) has them all, with FMI 3.0's types. The
 * value references are the enum below in both.
 *
 * Build (tests/test_fmu_param_types.py):
 *   cc -std=c99 -O2 -fPIC -shared -I<fmpy>/c-code [-DTYPED_FMI3] typedparams.c -o TypedParams.so
 */

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum {
    VR_COMMAND = 0, VR_MEASURED, VR_SCALE, VR_F32, VR_I8, VR_U8, VR_I16, VR_U16,
    VR_I32, VR_U32, VR_I64, VR_U64, VR_FLIP, VR_MODE, VR_LABEL, VR_TIME, N_VR
};

typedef struct {
    double v[N_VR]; /* every number, whatever its FMI type */
    char label[256];
} Model;

static void model_reset(Model *m) {
    int k;
    for (k = 0; k < N_VR; k++) m->v[k] = 1.0;
    m->v[VR_COMMAND] = m->v[VR_MEASURED] = m->v[VR_FLIP] = m->v[VR_TIME] = 0.0;
    strcpy(m->label, "x");
}

static double model_gain(const Model *m) {
    static const double MODE[3] = {1.0, 0.5, 2.0};
    double g = 1.0;
    int k, mode = (int)m->v[VR_MODE];
    for (k = VR_SCALE; k <= VR_U64; k++) g *= m->v[k];
    if (m->v[VR_FLIP] != 0.0) g = -g;
    g *= (mode >= 1 && mode <= 3) ? MODE[mode - 1] : 0.0;
    return g * (double)strlen(m->label);
}

static int set_label(Model *m, const char *text) {
    if (text == NULL || strlen(text) >= sizeof m->label) return 0;
    strcpy(m->label, text);
    return 1;
}

static void model_step(Model *m, double h) {
    m->v[VR_MEASURED] = model_gain(m) * m->v[VR_COMMAND];
    m->v[VR_TIME] += h;
}

#define IN_RANGE(vr) ((vr) < N_VR)

#ifndef TYPED_FMI3
/* ----------------------------------------------------------------- FMI 2.0 */
#include "fmi2Functions.h"

#define GUID "{3f0c1d2e-7a8b-4c5d-9e6f-a1b2c3d4e5f6}"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    Model *m;
    (void)name; (void)resources; (void)cb; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, GUID) != 0) return NULL;
    m = (Model *)calloc(1, sizeof(Model));
    if (m != NULL) model_reset(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String k[]) {
    (void)c; (void)on; (void)n; (void)k;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean sd, fmi2Real t1) {
    (void)c; (void)td; (void)tol; (void)t0; (void)sd; (void)t1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { model_reset((Model *)c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real x[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (!IN_RANGE(vr[k])) return fmi2Error;
        x[k] = ((Model *)c)->v[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real x[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (!IN_RANGE(vr[k])) return fmi2Error;
        ((Model *)c)->v[vr[k]] = x[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer x[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (!IN_RANGE(vr[k])) return fmi2Error;
        ((Model *)c)->v[vr[k]] = (double)x[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean x[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (!IN_RANGE(vr[k])) return fmi2Error;
        ((Model *)c)->v[vr[k]] = x[k] ? 1.0 : 0.0;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String x[]) {
    size_t k;
    for (k = 0; k < n; k++)
        if (vr[k] != VR_LABEL || !set_label((Model *)c, x[k])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nsp) {
    (void)t; (void)nsp;
    model_step((Model *)c, h);
    return fmi2OK;
}

/* what the FMU does not do */
#define NO { (void)c; return fmi2Error; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2Integer x[]) NO
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2Boolean x[]) NO
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference v[], size_t n, fmi2String x[]) NO
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) NO
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) NO
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) NO
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) NO
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) NO
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) NO
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dz[], fmi2Real du[]) NO
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n,
                                       const fmi2Integer o[], const fmi2Real x[]) NO
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference v[], size_t n,
                                        const fmi2Integer o[], fmi2Real x[]) NO
fmi2Status fmi2CancelStep(fmi2Component c) NO
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *x) NO
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *x) NO
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *x) NO
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *x) NO
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *x) NO

#else
/* ----------------------------------------------------------------- FMI 3.0 */
#include "fmi3Functions.h"

#define TOKEN "{8d7e6f5a-4b3c-4d2e-9f1a-0b1c2d3e4f5a}"

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean logging,
                                         fmi3Boolean eventMode, fmi3Boolean earlyReturn,
                                         const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    Model *m;
    (void)name; (void)resources; (void)visible; (void)logging; (void)eventMode;
    (void)earlyReturn; (void)req; (void)nreq; (void)env; (void)log; (void)update;
    if (token == NULL || strcmp(token, TOKEN) != 0) return NULL;
    m = (Model *)calloc(1, sizeof(Model));
    if (m != NULL) model_reset(m);
    return m;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String k[]) {
    (void)c; (void)on; (void)n; (void)k;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean td, fmi3Float64 tol,
                                       fmi3Float64 t0, fmi3Boolean sd, fmi3Float64 t1) {
    (void)td; (void)tol; (void)sd; (void)t1;
    ((Model *)c)->v[VR_TIME] = t0;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { model_reset((Model *)c); return fmi3OK; }

/* one setter per numeric type: every value is kept as a double */
#define SETTER(Name, T)                                                                   \
    fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t n,     \
                             const T x[], size_t nx) {                                    \
        size_t k;                                                                         \
        if (nx != n) return fmi3Error;                                                    \
        for (k = 0; k < n; k++) {                                                         \
            if (!IN_RANGE(vr[k])) return fmi3Error;                                       \
            ((Model *)c)->v[vr[k]] = (double)x[k];                                        \
        }                                                                                 \
        return fmi3OK;                                                                    \
    }
SETTER(Float32, fmi3Float32)
SETTER(Float64, fmi3Float64)
SETTER(Int8, fmi3Int8)
SETTER(UInt8, fmi3UInt8)
SETTER(Int16, fmi3Int16)
SETTER(UInt16, fmi3UInt16)
SETTER(Int32, fmi3Int32)
SETTER(UInt32, fmi3UInt32)
SETTER(Int64, fmi3Int64)
SETTER(UInt64, fmi3UInt64)
SETTER(Boolean, fmi3Boolean)

fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         const fmi3String x[], size_t nx) {
    size_t k;
    if (nx != n) return fmi3Error;
    for (k = 0; k < n; k++)
        if (vr[k] != VR_LABEL || !set_label((Model *)c, x[k])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                          fmi3Float64 x[], size_t nx) {
    size_t k;
    if (nx != n) return fmi3Error;
    for (k = 0; k < n; k++) {
        if (!IN_RANGE(vr[k])) return fmi3Error;
        x[k] = ((Model *)c)->v[vr[k]];
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean nsp,
                      fmi3Boolean *event, fmi3Boolean *terminate, fmi3Boolean *early,
                      fmi3Float64 *last) {
    (void)nsp;
    model_step((Model *)c, h);
    *event = *terminate = *early = fmi3False;
    *last = t + h;
    return fmi3OK;
}
#endif
