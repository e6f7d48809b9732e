<!-- A particle tracer (it splats to the whole film) with a spot, a point and an area light. -->
<scene version="3.0.0">
    <integrator type="ptracer">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, 4.5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="40"/>
            <integer name="height" value="30"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="-1.5, 3, 1" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <rgb name="intensity" value="30, 26, 20"/>
        <float name="cutoff_angle" value="30"/>
    </emitter>

    <emitter type="point">
        <point name="position" value="1.5, 1.5, 1.5"/>
        <rgb name="intensity" value="4, 6, 10"/>
    </emitter>

    <shape type="sphere">
        <point name="center" value="0, 2.8, -1"/>
        <float name="radius" value="0.25"/>
        <emitter type="area">
            <rgb name="radiance" value="6, 6, 6"/>
        </emitter>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="3"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.7, 0.7"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <translate z="-2"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6, 0.3, 0.2"/>
        </bsdf>
    </shape>

    <shape type="sphere">
        <point name="center" value="0.3, 0.5, 0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="roughconductor">
            <float name="alpha" value="0.2"/>
        </bsdf>
    </shape>
</scene>
