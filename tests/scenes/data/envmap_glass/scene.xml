<!-- A medium inside glass, lit by an EXR environment map; the path depth is unbounded (-1). -->
<scene version="3.0.0">
    <default name="spp" value="32"/>

    <integrator type="volpath">
        <integer name="max_depth" value="-1"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.2, 5" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/>
            <integer name="height" value="32"/>
        </film>
    </sensor>

    <emitter type="envmap">
        <string name="filename" value="sky.exr"/>
    </emitter>

    <shape type="sphere">
        <point name="center" value="0, 0.8, 0"/>
        <float name="radius" value="0.8"/>
        <bsdf type="dielectric"/>
        <medium type="homogeneous" name="interior">
            <rgb name="albedo" value="0.9, 0.7, 0.4"/>
            <float name="sigma_t" value="1.5"/>
        </medium>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="4"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>
</scene>
