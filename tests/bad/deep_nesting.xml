<scene version='3.0.0'>
<shape type='sphere'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
<bsdf type='twosided'>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</bsdf>
</shape>
</scene>
