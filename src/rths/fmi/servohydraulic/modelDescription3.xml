<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="ServoHydraulic"
  instantiationToken="{0c7d2e91-5a43-4f1b-b8e6-3d9a1f2c4b57}"
  description="Servo-hydraulic plant of the vRTHS benchmark (Silva et al. 2020): servo-valve, actuator and control-structure interaction under a proportional controller, discretised exactly at step_size; rths's actuator model servo-hydraulic, in C, FMI 3.0"
  author="rths"
  generationTool="rths fmus build (C source)"
  variableNamingConvention="flat">
  <CoSimulation
    modelIdentifier="ServoHydraulic3"
    needsExecutionTool="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canGetAndSetFMUState="false"
    canSerializeFMUState="false"
    providesDirectionalDerivatives="false"
    providesAdjointDerivatives="false"
    canHandleVariableCommunicationStepSize="false"
    hasEventMode="false"
    mightReturnEarlyFromDoStep="false"/>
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
    <Float64 name="command" valueReference="0" causality="input" variability="continuous" start="0.0" unit="m"
      description="Command displacement x_c at the end of the step"/>
    <Float64 name="restoring_force" valueReference="1" causality="input" variability="continuous" start="0.0" unit="N"
      description="Specimen restoring force r at the start of the step"/>
    <Float64 name="measured_displacement" valueReference="2" causality="output" variability="continuous" initial="exact" start="0.0" unit="m"
      description="Displacement x_m the actuator imposes on the specimen at the end of the step"/>
    <Float64 name="step_size" valueReference="3" causality="parameter" variability="fixed" initial="exact" start="0.0009765625" unit="s"
      description="Fixed internal step; the communication step must be a whole multiple of it"/>
    <Float64 name="delay" valueReference="4" causality="parameter" variability="fixed" initial="exact" start="0.0" unit="s"
      description="Extra pure delay before the plant (communication/computation), >= 0"/>
    <Float64 name="specimen_stiffness" valueReference="5" causality="parameter" variability="fixed" initial="exact" start="0.0" unit="N/m"
      description="Stiffness k the specimen force is scaled by (load (k_e/k) r); 0: the benchmark's linear specimen, restoring_force unused"/>
    <Float64 name="a1b0" valueReference="6" causality="parameter" variability="fixed" initial="exact" start="2.1283e13" unit="N/(m.s3)"
      description="Servo-valve gain a1*beta0 of a1b0/(s^2 + b1 s + b2)"/>
    <Float64 name="b1" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="425.0" unit="1/s"
      description="Servo-valve coefficient beta1"/>
    <Float64 name="b2" valueReference="8" causality="parameter" variability="fixed" initial="exact" start="99976.0" unit="1/s2"
      description="Servo-valve coefficient beta2"/>
    <Float64 name="a3" valueReference="9" causality="parameter" variability="fixed" initial="exact" start="3.3" unit="1/s"
      description="Actuator pole a3 of 1/(s + a3)"/>
    <Float64 name="a2" valueReference="10" causality="parameter" variability="fixed" initial="exact" start="4229700.0" unit="N/m"
      description="Control-structure interaction a2 (feedback a2 s)"/>
    <Float64 name="m_e" valueReference="11" causality="parameter" variability="fixed" initial="exact" start="29.13" unit="kg"
      description="Mass of the benchmark's specimen on the actuator"/>
    <Float64 name="zeta_e" valueReference="12" causality="parameter" variability="fixed" initial="exact" start="0.0097" unit="1"
      description="Damping ratio of the benchmark's specimen"/>
    <Float64 name="k_e" valueReference="13" causality="parameter" variability="fixed" initial="exact" start="1190000.0" unit="N/m"
      description="Stiffness of the benchmark's specimen"/>
    <Float64 name="gain" valueReference="14" causality="parameter" variability="fixed" initial="exact" start="1.0261" unit="1"
      description="Pre-gain on the reference of the proportional controller"/>
    <Float64 name="stroke" valueReference="15" causality="parameter" variability="fixed" initial="exact" start="0.0" unit="m"
      description="Stroke of the actuator: |measured_displacement| beyond it ends the test (fmi3DoStep sets terminateSimulation); 0: no limit"/>
    <Float64 name="time" valueReference="16" causality="independent" variability="continuous" unit="s"
      description="Simulation time"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
