<?xml version="1.0" encoding="utf-8"?>
<!-- The texture demo's held-out views: one sensor at $eye (not among the fitting views)
     with the albedo $tex (the truth, the initial or the recovered texture).
     Data (texture, sheet) comes from demo-texture-gen (see demos/texture/run): -D data=FOLDER. -->
<scene version="3.0.0">
    <default name="data" value="."/>
    <default name="tex" value="$data/truth.exr"/>
    <default name="eye" value="0, 0, 4"/>
    <default name="spp" value="16"/>
    <default name="res" value="384"/>

    <!-- The sheet is convex: light reaches it directly or not at all, so
         direct illumination (max_depth 2) is the whole picture. -->
    <integrator type="path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <!-- the held-out view -->
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="$eye" target="0.00, 0.00, -0.10" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="constant">
        <rgb name="radiance" value="0.5, 0.55, 0.6"/>
    </emitter>
    <emitter type="directional">
        <vector name="direction" value="0.5, -0.6, -0.6"/>
        <rgb name="irradiance" value="2.5, 2.4, 2.2"/>
    </emitter>

    <shape type="ply" id="sheet">
        <string name="filename" value="$data/sheet.ply"/>
        <bsdf type="diffuse">
            <texture type="bitmap" name="reflectance">
                <string name="filename" value="$tex"/>
                <string name="wrap_mode" value="clamp"/>
            </texture>
        </bsdf>
    </shape>
</scene>
