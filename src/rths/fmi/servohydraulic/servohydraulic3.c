/*
 * ServoHydraulic3.fmu: the servo-hydraulic plant of servohydraulic.c as an
 * FMI 3.0 co-simulation FMU (modelDescription3.xml: the same variables,
 * value references and units as the FMI 2.0 FMU, as Float64).
 *
 * The plant itself (parameters, discretisation, step, checks) is
 * servohydraulic.c, included here with its FMI 2.0 functions renamed and
 * hidden, so that this binary exports the FMI 3.0 API only.
 * The FMI 2.0 logger the plant calls is bridged to FMI 3.0's logMessage.
 *
 * FMI 3.0 only: two more variables, the parameter `stroke` (value reference
 * 15, m: |measured_displacement| beyond it ends the test, fmi3DoStep sets
 * terminateSimulation; 0, the default, is no limit) and the independent
 * variable `time` (16). No event mode, no early return, no FMU state.
 *
 * Build (what `rths fmus build` does):
 *   cc -std=c99 -O2 -fPIC -shared -ffp-contract=off -I<fmpy>/c-code \
 *      servohydraulic3.c -o binaries/x86_64-linux/ServoHydraulic3.so -lm
 */

/* the plant's FMI 2.0 functions become internal ones (sh3_fmi2DoStep, ...): the
   names of fmpy's fmi2Functions.h go through fmi2FullName, and the pragma keeps
   them out of the exported symbols */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#undef fmi2FullName
#define fmi2FullName(name) sh3_##name
#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif
#include "servohydraulic.c"
#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#include "fmi3Functions.h"

#define MODEL_TOKEN3 "{0c7d2e91-5a43-4f1b-b8e6-3d9a1f2c4b57}"

enum { VR_STROKE = N_VARIABLES, VR_TIME, N_VARIABLES3 };

typedef struct {
    Instance base; /* first: an Instance3 * is the plant's Instance * */
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    double stroke, time;
} Instance3;

/* the plant logs through an fmi2CallbackLogger: hand its message to logMessage */
static void bridge(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String fmt, ...) {
    Instance3 *m = (Instance3 *)env;
    char buffer[512];
    va_list ap;
    (void)name;
    if (m->log == NULL) return;
    va_start(ap, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, ap);
    va_end(ap);
    m->log(m->env, (fmi3Status)status, category, buffer);
}

static fmi3Status nope(Instance3 *m, const char *what) {
    logf_(&m->base, fmi2Error, "logStatusError", "%s is not supported", what);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    ((Instance3 *)instance)->base.logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "ServoHydraulic is a co-simulation FMU only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance3 *m;
    Instance *b;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* it never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    m = (Instance3 *)calloc(1, sizeof(Instance3));
    if (m == NULL) return NULL;
    b = &m->base;
    m->log = logMessage;
    m->env = instanceEnvironment;
    b->cb.logger = bridge;
    b->cb.componentEnvironment = m;
    b->name = (char *)malloc(strlen(instanceName ? instanceName : "") + 1);
    if (b->name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(b->name, instanceName ? instanceName : "");
    b->logging = loggingOn;
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_TOKEN3) != 0) {
        logf_(b, fmi2Error, "logStatusError", "wrong instantiationToken %s, expected %s",
              instantiationToken ? instantiationToken : "(null)", MODEL_TOKEN3);
    } else if (eventModeUsed) {
        logf_(b, fmi2Error, "logStatusError", "ServoHydraulic has no event mode (hasEventMode=false)");
    } else {
        reset_values(b);
        return m;
    }
    free(b->name);
    free(m);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    return fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible,
                                        loggingOn, instanceEnvironment, logMessage);
}

void fmi3FreeInstance(fmi3Instance instance) { fmi2FreeInstance(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance3 *m = (Instance3 *)instance;
    fmi2Status status = fmi2SetupExperiment(instance, toleranceDefined, tolerance, startTime,
                                            stopTimeDefined, stopTime);
    if (status != fmi2OK) return (fmi3Status)status;
    m->time = startTime;
    return (fmi3Status)fmi2EnterInitializationMode(instance);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Instance3 *m = (Instance3 *)instance;
    if (!(isfinite(m->stroke) && m->stroke >= 0.0))
        return (fmi3Status)fail(&m->base, "%s must be finite and >= 0, got %.17g", "stroke",
                                m->stroke);
    return (fmi3Status)fmi2ExitInitializationMode(instance);
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)fmi2Terminate(instance); }

fmi3Status fmi3Reset(fmi3Instance instance) {
    Instance3 *m = (Instance3 *)instance;
    m->stroke = 0.0;
    m->time = 0.0;
    return (fmi3Status)fmi2Reset(instance);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Instance3 *m = (Instance3 *)instance;
    size_t i;
    if (nValues != nValueReferences)
        return (fmi3Status)fail(&m->base, "%s (nValues %.0f)", "every variable is a scalar",
                                (double)nValues);
    for (i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] == VR_STROKE)
            values[i] = m->stroke;
        else if (valueReferences[i] == VR_TIME)
            values[i] = m->time;
        else if (fmi2GetReal(instance, &valueReferences[i], 1, &values[i]) != fmi2OK)
            return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Instance3 *m = (Instance3 *)instance;
    Phase phase = m->base.phase;
    size_t i;
    if (nValues != nValueReferences)
        return (fmi3Status)fail(&m->base, "%s (nValues %.0f)", "every variable is a scalar",
                                (double)nValues);
    for (i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] == VR_STROKE) {
            if (!(phase == INSTANTIATED || phase == INITIALISATION))
                return (fmi3Status)fail(&m->base, "%s can only be set before initialisation ends (%g)",
                                        "stroke", values[i]);
            m->stroke = values[i];
        } else if (valueReferences[i] == VR_TIME) {
            return (fmi3Status)fail(&m->base, "%s %.0f", "cannot set the independent variable time",
                                    (double)VR_TIME);
        } else if (fmi2SetReal(instance, &valueReferences[i], 1, &values[i]) != fmi2OK) {
            return fmi3Error;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance3 *m3 = (Instance3 *)instance;
    Instance *m = &m3->base;
    double command = m->v[VR_COMMAND], force = m->v[VR_RESTORING_FORCE], ratio, measured = 0.0;
    long n, i;
    (void)noSetFMUStatePriorToCurrentPoint;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = t;
    if (m->phase != STEPPING) {
        logf_(m, fmi2Error, "logStatusError", "fmi3DoStep at t = %.17g: not initialised", t);
        return fmi3Error;
    }
    ratio = h / m->dt;
    n = (long)floor(ratio + 0.5);
    if (n < 1 || fabs(ratio - (double)n) > STEP_TOLERANCE * (double)n) {
        logf_(m, fmi2Error, "logStatusError",
              "fmi3DoStep at t = %.17g: the communication step %.17g s is not a whole multiple "
              "of step_size = %.17g s",
              t, h, m->dt);
        return fmi3Error;
    }
    if (!isfinite(command) || !isfinite(force)) {
        logf_(m, fmi2Error, "logStatusError", "fmi3DoStep at t = %.17g: input %s is not finite",
              t, isfinite(command) ? "restoring_force" : "command");
        return fmi3Error;
    }
    for (i = 0; i < n; i++) measured = step(m, command, force);
    if (!isfinite(measured)) {
        logf_(m, fmi2Error, "logStatusError",
              "fmi3DoStep at t = %.17g: measured_displacement diverged", t);
        return fmi3Error;
    }
    m->v[VR_MEASURED] = measured;
    m3->time = t + h;
    *lastSuccessfulTime = m3->time;
    if (m3->stroke > 0.0 && fabs(measured) > m3->stroke) {
        /* the piston at its end stop: the test ends here */
        logf_(m, fmi2Warning, "logStatusWarning",
              "measured_displacement %.6g m at t = %.17g exceeds the stroke %.6g m", measured,
              m3->time, m3->stroke);
        *terminateSimulation = fmi3True;
    }
    return fmi3OK;
}

/* --- the rest of the FMI 3.0 API: nothing to do for this plant (generated from
   fmi3FunctionTypes.h; getters and setters of no variable succeed) */
fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3EnterEventMode");
}
fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetFloat32");
}
fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetInt8");
}
fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetUInt8");
}
fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetInt16");
}
fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetUInt16");
}
fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetInt32");
}
fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetUInt32");
}
fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetInt64");
}
fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetUInt64");
}
fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetBoolean");
}
fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetString");
}
fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetBinary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3GetClock");
}
fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetFloat32");
}
fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetInt8");
}
fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetUInt8");
}
fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetInt16");
}
fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetUInt16");
}
fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetInt32");
}
fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetUInt32");
}
fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetInt64");
}
fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetUInt64");
}
fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetBoolean");
}
fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetString");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetBinary");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    return nValueReferences == 0 ? fmi3OK : nope((Instance3 *)instance, "fmi3SetClock");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) {
    return nope((Instance3 *)instance, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    return nope((Instance3 *)instance, "fmi3GetVariableDependencies");
}
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    return nope((Instance3 *)instance, "fmi3GetFMUState");
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return nope((Instance3 *)instance, "fmi3SetFMUState");
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    return nope((Instance3 *)instance, "fmi3FreeFMUState");
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size) {
    return nope((Instance3 *)instance, "fmi3SerializedFMUStateSize");
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    return nope((Instance3 *)instance, "fmi3SerializeFMUState");
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState* FMUState) {
    return nope((Instance3 *)instance, "fmi3DeserializeFMUState");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return nope((Instance3 *)instance, "fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return nope((Instance3 *)instance, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3EnterConfigurationMode");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3ExitConfigurationMode");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    return nope((Instance3 *)instance, "fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    return nope((Instance3 *)instance, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    return nope((Instance3 *)instance, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    return nope((Instance3 *)instance, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) {
    return nope((Instance3 *)instance, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return nope((Instance3 *)instance, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) {
    return nope((Instance3 *)instance, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return nope((Instance3 *)instance, "fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3EvaluateDiscreteStates");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime) {
    return nope((Instance3 *)instance, "fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    return nope((Instance3 *)instance, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    return nope((Instance3 *)instance, "fmi3SetTime");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    return nope((Instance3 *)instance, "fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    return nope((Instance3 *)instance, "fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    return nope((Instance3 *)instance, "fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    return nope((Instance3 *)instance, "fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    return nope((Instance3 *)instance, "fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) {
    return nope((Instance3 *)instance, "fmi3GetNumberOfEventIndicators");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) {
    return nope((Instance3 *)instance, "fmi3GetNumberOfContinuousStates");
}
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return nope((Instance3 *)instance, "fmi3EnterStepMode");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    return nope((Instance3 *)instance, "fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    return nope((Instance3 *)instance, "fmi3ActivateModelPartition");
}
