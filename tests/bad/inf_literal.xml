<scene version='3.0.0'>
<emitter type='point'>
<rgb name='intensity' value='1, inf, 1'/>
</emitter>
</scene>
