<scene version="3.0.0">
    <!-- relative to this file's folder: parts/deep/floor.xml -->
    <include filename="deep/floor.xml"/>

    <shape type="sphere">
        <point name="center" value="0, 0.6, 0"/>
        <float name="radius" value="0.6"/>
        <bsdf type="diffuse">
            <!-- found through <path value="textures"/>, not the parts/tiles.png beside this file -->
            <texture type="bitmap" name="reflectance">
                <string name="filename" value="tiles.png"/>
            </texture>
        </bsdf>
    </shape>
</scene>
