<?xml version="1.0" encoding="utf-8"?>
<!-- The texture demo's starting point: the same 8 views of the sheet with a constant
     grey albedo (the texture whose texels `pbdr optimize` fits).
     Data (texture, sheet) comes from demo-texture-gen (see demos/texture/run): -D data=FOLDER. -->
<scene version="3.0.0">
    <default name="data" value="."/>
    <default name="spp" value="16"/>
    <default name="res" value="384"/>
    <default name="wide" value="$res"/>

    <!-- The sheet is convex: light reaches it directly or not at all, so
         direct illumination (max_depth 2) is the whole picture. -->
    <integrator type="path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <!-- close-up of the top-left quadrant -->
    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="-0.75, 0.80, 1.90" target="-0.48, 0.50, -0.06" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- close-up of the top-right quadrant -->
    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="0.75, 0.80, 1.90" target="0.48, 0.50, -0.06" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- close-up of the bottom-left quadrant -->
    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="-0.75, -0.80, 1.90" target="-0.48, -0.50, -0.06" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- close-up of the bottom-right quadrant -->
    <sensor type="perspective">
        <float name="fov" value="32"/>
        <transform name="to_world">
            <lookat origin="0.75, -0.80, 1.90" target="0.48, -0.50, -0.06" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- the whole sheet from 35 degrees left -->
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="-2.30, 0.30, 3.30" target="0.00, 0.00, -0.10" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$wide"/>
            <integer name="height" value="$wide"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- the whole sheet from 35 degrees right -->
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="2.30, -0.30, 3.30" target="0.00, 0.00, -0.10" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$wide"/>
            <integer name="height" value="$wide"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- the whole sheet from 35 degrees above -->
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0.30, 2.30, 3.30" target="0.00, 0.00, -0.10" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$wide"/>
            <integer name="height" value="$wide"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <!-- the whole sheet from 35 degrees below -->
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="-0.30, -2.30, 3.30" target="0.00, 0.00, -0.10" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$wide"/>
            <integer name="height" value="$wide"/>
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
                <string name="filename" value="$data/init.exr"/>
                <string name="wrap_mode" value="clamp"/>
            </texture>
        </bsdf>
    </shape>
</scene>
