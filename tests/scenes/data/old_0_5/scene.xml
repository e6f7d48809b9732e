<?xml version="1.0" encoding="utf-8"?>
<!-- A Mitsuba 0.5 scene as such files were written: <lookAt>, camelCase properties. -->
<scene version="0.5.0">
    <integrator type="path">
        <integer name="maxDepth" value="6"/>
        <integer name="rrDepth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fovAxis" value="x"/>
        <transform name="toWorld">
            <lookAt origin="0, 1, 4" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sampleCount" value="16"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="40"/>
            <integer name="height" value="30"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="sphere">
        <point name="center" value="0, 0.5, 0"/>
        <float name="radius" value="0.5"/>
        <bsdf type="roughplastic">
            <float name="intIOR" value="1.5"/>
            <rgb name="diffuseReflectance" value="0.7, 0.3, 0.2"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="toWorld">
            <rotate x="1" angle="-90"/>
            <scale value="3"/>
        </transform>
        <bsdf type="diffuse"/>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.8"/>
    </emitter>
</scene>
