<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="Path and errors" containers="1">
   <Container>
    <DockSplitter orientation="-" count="1" sizes="1">
     <DockSplitter orientation="|" count="2" sizes="0.500000;0.500000">
      <DockArea name="...">
       <plot style="Lines" flip_y="false" flip_x="false" mode="XYPlot">
        <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
        <limitY />
        <curve name="/odom/pose/pose/position/[x;y]" color="#1f77b4" curve_x="/odom/pose/pose/position/x" curve_y="/odom/pose/pose/position/y" />
        <curve name="/reference/pose/position/[x;y]" color="#2ca02c" curve_x="/reference/pose/position/x" curve_y="/reference/pose/position/y" />
       </plot>
      </DockArea>
      <DockSplitter orientation="-" count="3" sizes="0.450000;0.300000;0.250000">
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/tracking_error/data[0]" color="#1f77b4" />
         <curve name="/tracking_error/data[1]" color="#ff7f0e" />
         <curve name="/tracking_error/data[2]" color="#2ca02c" />
         <curve name="/tracking_error/data[3]" color="#d62728" />
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/controller/pid/azimuth/cross_track/position" color="#9467bd" />
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="Dots" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="3.500000" bottom="-0.500000" left="0.000000" right="1.000000" />
         <limitY min="-0.5" max="3.5" />
         <curve name="/episode/outcome/episode/code" color="#d62728" />
        </plot>
       </DockArea>
      </DockSplitter>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="Torques and PID terms" containers="1">
   <Container>
    <DockSplitter orientation="-" count="1" sizes="1">
     <DockSplitter orientation="|" count="2" sizes="0.500000;0.500000">
      <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/wheel_torques/data[0]" color="#1f77b4" />
         <curve name="/wheel_torques/data[1]" color="#ff7f0e" />
         <curve name="/joint_states/right_wheel_joint/effort" color="#aec7e8" />
         <curve name="/joint_states/left_wheel_joint/effort" color="#ffbb78" />
         <curve name="/controller/pid/velocity/limit/position" color="#d62728" />
         <curve name="-limit" color="#d62728" />
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/controller/pid/velocity/saturated/position" color="#1f77b4" />
         <curve name="/controller/pid/azimuth/saturated/position" color="#ff7f0e" />
        </plot>
       </DockArea>
      </DockSplitter>
      <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/controller/pid/velocity/p/position" color="#1f77b4" />
         <curve name="/controller/pid/velocity/i/position" color="#ff7f0e" />
         <curve name="/controller/pid/velocity/d/position" color="#2ca02c" />
         <curve name="/controller/pid/velocity/unclamped/position" color="#7f7f7f" />
         <curve name="/controller/pid/velocity/applied/position" color="#d62728" />
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000" />
         <limitY />
         <curve name="/controller/pid/azimuth/p/position" color="#1f77b4" />
         <curve name="/controller/pid/azimuth/i/position" color="#ff7f0e" />
         <curve name="/controller/pid/azimuth/d/position" color="#2ca02c" />
         <curve name="/controller/pid/azimuth/unclamped/position" color="#7f7f7f" />
         <curve name="/controller/pid/azimuth/applied/position" color="#d62728" />
        </plot>
       </DockArea>
      </DockSplitter>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0" />
 </tabbed_widget>
 <use_relative_time_offset enabled="1" />
 <Plugins>
  <plugin ID="DataLoad MCAP" />
 </Plugins>
 <customMathEquations>
  <snippet name="-limit" language="LUA">
   <global></global>
   <function>return -value</function>
   <linked_source>/controller/pid/velocity/limit/position</linked_source>
  </snippet>
 </customMathEquations>
 <snippets />
</root>
