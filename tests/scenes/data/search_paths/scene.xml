<!-- Mitsuba's own file rules: a <path> search folder, nested includes (each relative to the
     file that includes it), a $param default naming a texture. -->
<scene version="3.0.0">
    <default name="floor_texture" value="bricks.png"/>
    <path value="textures"/>

    <integrator type="path">
        <integer name="max_depth" value="4"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, 4" target="0, 0.3, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="16"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="40"/>
            <integer name="height" value="30"/>
        </film>
    </sensor>

    <emitter type="constant"/>

    <include filename="parts/objects.xml"/>
</scene>
