<?xml version="1.0" encoding="utf-8"?>
<!-- The cloud demo's starting point: the same 8 views of a constant density
     (the grid whose voxels `pbdr optimize` fits).
     Grids come from demo-cloud-gen (see demos/cloud/run): -D data=FOLDER. -->
<scene version="3.0.0">
    <default name="data" value="."/>
    <default name="spp" value="16"/>
    <default name="res" value="64"/>
    <default name="max_depth" value="6"/>

    <integrator type="volpath">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0.5000, 1.0953, 2.7216" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="2.1016, 0.1006, 2.1016" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="2.7216, 1.0953, 0.5000" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="2.1016, 0.1006, -1.1016" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0.5000, 1.0953, -1.7216" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="-1.1016, 0.1006, -1.1016" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="-1.7216, 1.0953, 0.5000" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="-1.1016, 0.1006, 2.1016" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="constant">
        <rgb name="radiance" value="0.35, 0.45, 0.65"/>
    </emitter>
    <emitter type="directional">
        <vector name="direction" value="-0.5, -1, -0.3"/>
        <rgb name="irradiance" value="4, 3.8, 3.4"/>
    </emitter>

    <shape type="cube">
        <transform name="to_world">
            <scale value="0.5"/>
            <translate x="0.5" y="0.5" z="0.5"/>
        </transform>
        <bsdf type="null"/>
        <medium type="heterogeneous" name="interior" id="cloud">
            <volume type="gridvolume" name="sigma_t">
                <string name="filename" value="$data/init.vol"/>
            </volume>
            <float name="albedo" value="0.8"/>
            <integer name="majorant_resolution_factor" value="8"/>
        </medium>
    </shape>
</scene>
