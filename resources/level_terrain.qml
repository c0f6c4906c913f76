<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>
<!-- SPDX-License-Identifier: GPL-2.0-or-later -->
<!-- The default level style, written by QGIS 3.22 itself: a graduated renderer on the height of each
     triangle's highest corner (z_max of its Polygon Z geometry), plain fills (fast to draw) from the colour
     ramp below, no outline, not clipped to the map (QGIS's clipping took a twentieth of the drawing time
     of N44W072's finest level, and a triangle needs none: Qt clips it). It holds one class, the pattern of
     all: core/geopackage/styles.py makes the classes (a round step over the DEM's heights, coloured from
     the ramp). The level's second style, "terrain, outlined", is this one with its outline on: its width
     is in metres on the ground, set from the level's mean triangle size, so that it is a faint hairline
     where the triangles are a few pixels wide and a line (at most 0.2 mm) once zoomed in. -->
<qgis version="3.22.16-Białowieża" styleCategories="Symbology">
  <renderer-v2 symbollevels="0" type="graduatedSymbol" forceraster="0" referencescale="-1" attr="z_max($geometry)" enableorderby="0" graduatedMethod="GraduatedColor">
    <ranges>
      <range render="true" label="0 - 1" lower="0.000000000000000" symbol="0" upper="1.000000000000000"/>
    </ranges>
    <symbols>
      <symbol force_rhr="0" type="fill" name="0" alpha="1" clip_to_extent="0">
        <data_defined_properties>
          <Option type="Map">
            <Option value="" type="QString" name="name"/>
            <Option name="properties"/>
            <Option value="collection" type="QString" name="type"/>
          </Option>
        </data_defined_properties>
        <layer enabled="1" class="SimpleFill" locked="0" pass="0">
          <Option type="Map">
            <Option value="3x:0,0,0,0,1,0.2" type="QString" name="border_width_map_unit_scale"/>
            <Option value="0,97,71,255" type="QString" name="color"/>
            <Option value="bevel" type="QString" name="joinstyle"/>
            <Option value="0,0" type="QString" name="offset"/>
            <Option value="3x:0,0,0,0,0,0" type="QString" name="offset_map_unit_scale"/>
            <Option value="MM" type="QString" name="offset_unit"/>
            <Option value="0,0,0,110" type="QString" name="outline_color"/>
            <Option value="no" type="QString" name="outline_style"/>
            <Option value="1" type="QString" name="outline_width"/>
            <Option value="RenderMetersInMapUnits" type="QString" name="outline_width_unit"/>
            <Option value="solid" type="QString" name="style"/>
          </Option>
          <prop k="border_width_map_unit_scale" v="3x:0,0,0,0,1,0.2"/>
          <prop k="color" v="0,97,71,255"/>
          <prop k="joinstyle" v="bevel"/>
          <prop k="offset" v="0,0"/>
          <prop k="offset_map_unit_scale" v="3x:0,0,0,0,0,0"/>
          <prop k="offset_unit" v="MM"/>
          <prop k="outline_color" v="0,0,0,110"/>
          <prop k="outline_style" v="no"/>
          <prop k="outline_width" v="1"/>
          <prop k="outline_width_unit" v="RenderMetersInMapUnits"/>
          <prop k="style" v="solid"/>
          <data_defined_properties>
            <Option type="Map">
              <Option value="" type="QString" name="name"/>
              <Option name="properties"/>
              <Option value="collection" type="QString" name="type"/>
            </Option>
          </data_defined_properties>
        </layer>
      </symbol>
    </symbols>
    <colorramp type="gradient" name="[source]">
      <Option type="Map">
        <Option value="0,97,71,255" type="QString" name="color1"/>
        <Option value="255,255,255,255" type="QString" name="color2"/>
        <Option value="0" type="QString" name="discrete"/>
        <Option value="gradient" type="QString" name="rampType"/>
        <Option value="0.1;16,122,47,255:0.25;232,215,125,255:0.5;161,67,0,255:0.75;130,30,30,255:0.9;110,110,110,255" type="QString" name="stops"/>
      </Option>
      <prop k="color1" v="0,97,71,255"/>
      <prop k="color2" v="255,255,255,255"/>
      <prop k="discrete" v="0"/>
      <prop k="rampType" v="gradient"/>
      <prop k="stops" v="0.1;16,122,47,255:0.25;232,215,125,255:0.5;161,67,0,255:0.75;130,30,30,255:0.9;110,110,110,255"/>
    </colorramp>
    <classificationMethod id="EqualInterval">
      <symmetricMode enabled="0" astride="0" symmetrypoint="0"/>
      <labelFormat format="%1 - %2 m" labelprecision="0" trimtrailingzeroes="1"/>
      <parameters>
        <Option/>
      </parameters>
      <extraInformation/>
    </classificationMethod>
    <rotation/>
    <sizescale/>
  </renderer-v2>
  <blendMode>0</blendMode>
  <featureBlendMode>0</featureBlendMode>
  <layerGeometryType>2</layerGeometryType>
</qgis>
