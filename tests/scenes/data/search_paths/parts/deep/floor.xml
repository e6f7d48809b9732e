<scene version="3.0.0">
    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="3"/>
        </transform>
        <bsdf type="diffuse">
            <texture type="bitmap" name="reflectance">
                <string name="filename" value="$floor_texture"/>
            </texture>
        </bsdf>
    </shape>
</scene>
