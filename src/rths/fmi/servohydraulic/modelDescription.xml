<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="ServoHydraulic"
  guid="{6b1f4a52-8d0e-4c3b-9a57-2f1e0c9d7a31}"
  description="Servo-hydraulic plant of the vRTHS benchmark (Silva et al. 2020): servo-valve, actuator and control-structure interaction under a proportional controller, discretised exactly at step_size; rths's actuator model servo-hydraulic, in C"
  author="rths"
  generationTool="rths fmus build (C source)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="ServoHydraulic"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="false"
    canInterpolateInputs="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="servohydraulic.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="N/(m.s3)"><BaseUnit kg="1" s="-5"/></Unit>
    <Unit name="1/s"><BaseUnit s="-1"/></Unit>
    <Unit name="1/s2"><BaseUnit s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0.0" stepSize="0.0009765625"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="command" valueReference="0" causality="input" variability="continuous" description="Command displacement x_c at the end of the step"><Real unit="m" start="0.0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="restoring_force" valueReference="1" causality="input" variability="continuous" description="Specimen restoring force r at the start of the step"><Real unit="N" start="0.0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="measured_displacement" valueReference="2" causality="output" variability="continuous" initial="exact" description="Displacement x_m the actuator imposes on the specimen at the end of the step"><Real unit="m" start="0.0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="step_size" valueReference="3" causality="parameter" variability="fixed" initial="exact" description="Fixed internal step; the communication step must be a whole multiple of it"><Real unit="s" start="0.0009765625"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="delay" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="Extra pure delay before the plant (communication/computation), >= 0"><Real unit="s" start="0.0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="specimen_stiffness" valueReference="5" causality="parameter" variability="fixed" initial="exact" description="Stiffness k the specimen force is scaled by (load (k_e/k) r); 0: the benchmark's linear specimen, restoring_force unused"><Real unit="N/m" start="0.0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="a1b0" valueReference="6" causality="parameter" variability="fixed" initial="exact" description="Servo-valve gain a1*beta0 of a1b0/(s^2 + b1 s + b2)"><Real unit="N/(m.s3)" start="2.1283e13"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="b1" valueReference="7" causality="parameter" variability="fixed" initial="exact" description="Servo-valve coefficient beta1"><Real unit="1/s" start="425.0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="b2" valueReference="8" causality="parameter" variability="fixed" initial="exact" description="Servo-valve coefficient beta2"><Real unit="1/s2" start="99976.0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="a3" valueReference="9" causality="parameter" variability="fixed" initial="exact" description="Actuator pole a3 of 1/(s + a3)"><Real unit="1/s" start="3.3"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="a2" valueReference="10" causality="parameter" variability="fixed" initial="exact" description="Control-structure interaction a2 (feedback a2 s)"><Real unit="N/m" start="4229700.0"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="m_e" valueReference="11" causality="parameter" variability="fixed" initial="exact" description="Mass of the benchmark's specimen on the actuator"><Real unit="kg" start="29.13"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="zeta_e" valueReference="12" causality="parameter" variability="fixed" initial="exact" description="Damping ratio of the benchmark's specimen"><Real unit="1" start="0.0097"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="k_e" valueReference="13" causality="parameter" variability="fixed" initial="exact" description="Stiffness of the benchmark's specimen"><Real unit="N/m" start="1190000.0"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="gain" valueReference="14" causality="parameter" variability="fixed" initial="exact" description="Pre-gain on the reference of the proportional controller"><Real unit="1" start="1.0261"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
