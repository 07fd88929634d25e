<scene version='3.0.0'>
<shape type='sphere'>
<bsdf type='diffuse'>
<float name='reflectance' value='x'/>
</bsdf>
</shape>
</scene>
