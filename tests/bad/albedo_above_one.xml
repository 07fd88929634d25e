<scene version='3.0.0'>
<shape type='sphere'>
<bsdf type='diffuse'>
<rgb name='reflectance' value='0.5, 1.5, 0.5'/>
</bsdf>
</shape>
</scene>
