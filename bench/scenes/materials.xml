<?xml version="1.0" encoding="utf-8"?>
<!-- bench-accuracy's material scene: the parameters of the non-diffuse
     materials and of the emitters (bench/run accuracy). A mirror reflects a
     lit wall, a glass slab stands before another wall, a rough conductor
     sphere and a rough plastic sphere sit on a diffuse floor; a point light
     and a sun light the room, a sky fills the rest. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="128"/>
    <default name="max_depth" value="4"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world">
            <lookat origin="0, 1.2, 3.2" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="constant" id="sky">
        <rgb name="radiance" value="0.2, 0.25, 0.3"/>
    </emitter>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.3, -1, -0.4"/>
        <rgb name="irradiance" value="1.5, 1.4, 1.2"/>
    </emitter>
    <emitter type="point" id="lamp">
        <point name="position" x="0.6" y="1.6" z="1.2"/>
        <rgb name="intensity" value="3, 3, 3"/>
    </emitter>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="2"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="back_wall">
        <transform name="to_world">
            <scale value="2"/>
            <translate z="-1.2"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6, 0.3, 0.2"/>
        </bsdf>
    </shape>
    <!-- a mirror on the left, turned towards the camera -->
    <shape type="rectangle" id="mirror_shape">
        <transform name="to_world">
            <scale x="0.5" y="0.6"/>
            <rotate y="1" angle="50"/>
            <translate x="-1.1" y="0.6" z="-0.3"/>
        </transform>
        <bsdf type="conductor" id="mirror">
            <string name="material" value="none"/>
            <rgb name="specular_reflectance" value="0.9, 0.9, 0.9"/>
        </bsdf>
    </shape>
    <!-- a glass slab on the right, before the back wall -->
    <shape type="cube" id="slab">
        <transform name="to_world">
            <scale x="0.35" y="0.45" z="0.05"/>
            <translate x="0.9" y="0.45" z="-0.6"/>
        </transform>
        <bsdf type="dielectric" id="glass">
            <rgb name="specular_transmittance" value="0.9, 0.95, 0.9"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="metal_ball">
        <point name="center" x="-0.35" y="0.3" z="0.1"/>
        <float name="radius" value="0.3"/>
        <bsdf type="roughconductor" id="metal">
            <string name="material" value="Au"/>
            <float name="alpha" value="0.2"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="plastic_ball">
        <point name="center" x="0.35" y="0.25" z="0.4"/>
        <float name="radius" value="0.25"/>
        <bsdf type="roughplastic" id="plastic">
            <rgb name="diffuse_reflectance" value="0.2, 0.4, 0.7"/>
            <float name="alpha" value="0.15"/>
        </bsdf>
    </shape>
</scene>
