<scene version='3.0.0'>
<sensor type='perspective'>
<film type='hdrfilm'>
<bsdf type='diffuse'/>
</film>
</sensor>
</scene>
