<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TypedParams"
  guid="{3f0c1d2e-7a8b-4c5d-9e6f-a1b2c3d4e5f6}"
  description="rths tests: an ideal actuator whose gain is set by a Real, an Integer, a Boolean, an Enumeration and a String parameter"
  generationTool="rths tests (C source)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="TypedParams" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Mode">
      <Enumeration>
        <Item name="unit" value="1" description="gain x 1"/>
        <Item name="half" value="2" description="gain x 0.5"/>
        <Item name="double" value="3" description="gain x 2"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="command" valueReference="0" causality="input" variability="continuous">
      <Real unit="m" start="0.0"/></ScalarVariable>
    <ScalarVariable name="measured_displacement" valueReference="1" causality="output" variability="continuous" initial="exact">
      <Real unit="m" start="0.0"/></ScalarVariable>
    <ScalarVariable name="scale" valueReference="2" causality="parameter" variability="fixed" initial="exact">
      <Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="i32" valueReference="8" causality="parameter" variability="fixed" initial="exact">
      <Integer start="1"/></ScalarVariable>
    <ScalarVariable name="flip" valueReference="12" causality="parameter" variability="fixed" initial="exact">
      <Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="13" causality="parameter" variability="fixed" initial="exact">
      <Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <ScalarVariable name="label" valueReference="14" causality="parameter" variability="fixed" initial="exact">
      <String start="x"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
