<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="TypedParams"
  instantiationToken="{8d7e6f5a-4b3c-4d2e-9f1a-0b1c2d3e4f5a}"
  description="rths tests: an ideal actuator whose gain is set by a parameter of every FMI 3.0 type rths sets"
  generationTool="rths tests (C source)" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="TypedParams3" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false" canSerializeFMUState="false" hasEventMode="false"
    mightReturnEarlyFromDoStep="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="Mode">
      <Item name="unit" value="1" description="gain x 1"/>
      <Item name="half" value="2" description="gain x 0.5"/>
      <Item name="double" value="3" description="gain x 2"/>
    </EnumerationType>
  </TypeDefinitions>
  <ModelVariables>
    <Float64 name="command" valueReference="0" causality="input" variability="continuous" start="0.0" unit="m"/>
    <Float64 name="measured_displacement" valueReference="1" causality="output" variability="continuous" initial="exact" start="0.0" unit="m"/>
    <Float64 name="scale" valueReference="2" causality="parameter" variability="fixed" initial="exact" start="1.0"/>
    <Float32 name="f32" valueReference="3" causality="parameter" variability="fixed" initial="exact" start="1.0"/>
    <Int8 name="i8" valueReference="4" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <UInt8 name="u8" valueReference="5" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <Int16 name="i16" valueReference="6" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <UInt16 name="u16" valueReference="7" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <Int32 name="i32" valueReference="8" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <UInt32 name="u32" valueReference="9" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <Int64 name="i64" valueReference="10" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <UInt64 name="u64" valueReference="11" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <Boolean name="flip" valueReference="12" causality="parameter" variability="fixed" initial="exact" start="false"/>
    <Enumeration name="mode" valueReference="13" declaredType="Mode" causality="parameter" variability="fixed" initial="exact" start="1"/>
    <String name="label" valueReference="14" causality="parameter" variability="fixed" initial="exact"><Start value="x"/></String>
    <Float64 name="time" valueReference="15" causality="independent" variability="continuous" unit="s"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
  </ModelStructure>
</fmiModelDescription>
