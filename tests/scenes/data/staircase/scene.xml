<!-- A staircase-like interior: ten steps between two walls under a ceiling, lit through one
     small window; its own depth is 65 bounces, as in the staircase scenes of Bitterli's set. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="65"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="55"/>
        <transform name="to_world">
            <lookat origin="0.3, 1.2, 3.2" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="256"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="128"/>
            <integer name="height" value="96"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="wood">
        <rgb name="reflectance" value="0.6, 0.45, 0.3"/>
    </bsdf>
    <bsdf type="diffuse" id="plaster">
        <rgb name="reflectance" value="0.85, 0.85, 0.8"/>
    </bsdf>

    <!-- floor, ceiling, back wall and two side walls: a closed room -->
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale x="1.5" y="1" z="2"/></transform>
        <ref id="plaster"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><scale x="1.5" y="1" z="2"/><translate y="2.5"/></transform>
        <ref id="plaster"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="1.5" y="1.25"/><translate y="1.25" z="-1.8"/></transform>
        <ref id="plaster"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="90"/><scale x="1" y="1.25" z="2"/><translate x="-1.3" y="1.25"/></transform>
        <ref id="plaster"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="-90"/><scale x="1" y="1.25" z="2"/><translate x="1.3" y="1.25"/></transform>
        <ref id="plaster"/>
    </shape>

    <!-- the window: a small emitter high on the left wall -->
    <shape type="rectangle">
        <transform name="to_world"><rotate y="1" angle="90"/><scale x="1" y="0.25" z="0.4"/><translate x="-1.29" y="2.0" z="-0.8"/></transform>
        <emitter type="area"><rgb name="radiance" value="40, 38, 34"/></emitter>
    </shape>

    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.10" z="0.15"/>
            <translate x="0" y="0.10" z="1.20"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.20" z="0.15"/>
            <translate x="0" y="0.20" z="0.90"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.30" z="0.15"/>
            <translate x="0" y="0.30" z="0.60"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.40" z="0.15"/>
            <translate x="0" y="0.40" z="0.30"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.50" z="0.15"/>
            <translate x="0" y="0.50" z="0.00"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.60" z="0.15"/>
            <translate x="0" y="0.60" z="-0.30"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.70" z="0.15"/>
            <translate x="0" y="0.70" z="-0.60"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.80" z="0.15"/>
            <translate x="0" y="0.80" z="-0.90"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="0.90" z="0.15"/>
            <translate x="0" y="0.90" z="-1.20"/>
        </transform>
        <ref id="wood"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="1.2" y="1.00" z="0.15"/>
            <translate x="0" y="1.00" z="-1.50"/>
        </transform>
        <ref id="wood"/>
    </shape>
</scene>
