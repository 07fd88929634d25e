<?xml version='1.0'?>
<!DOCTYPE scene [
<!ENTITY x SYSTEM 'file:///etc/hostname'>
]>
<scene version='3.0.0'>
<shape type='obj'>
<string name='filename' value='&x;'/>
</shape>
</scene>
