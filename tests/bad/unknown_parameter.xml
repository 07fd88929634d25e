<scene version='3.0.0'>
<shape type='sphere'>
<float name='radiu' value='1'/>
</shape>
</scene>
