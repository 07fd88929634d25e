<?xml version="1.0" encoding="utf-8"?>
<!-- The cloud demo's held-out views: one sensor at $eye (not among the fitting
     views), the grid $grid (the truth, the initial or the optimised one).
     Grids come from demo-cloud-gen (see demos/cloud/run): -D data=FOLDER. -->
<scene version="3.0.0">
    <default name="data" value="."/>
    <default name="grid" value="$data/truth.vdb"/>
    <default name="eye" value="1.2210, 1.8192, 2.2406"/>
    <default name="spp" value="16"/>
    <default name="res" value="64"/>
    <default name="max_depth" value="6"/>

    <integrator type="volpath">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="$eye" target="0.5, 0.5, 0.5" up="0, 1, 0"/>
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
                <string name="filename" value="$grid"/>
            </volume>
            <float name="albedo" value="0.8"/>
            <integer name="majorant_resolution_factor" value="8"/>
        </medium>
    </shape>
</scene>
