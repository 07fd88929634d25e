<?xml version='1.0'?>
<!DOCTYPE scene [
<!ENTITY a 'aaaaaaaaaa'>
<!ENTITY e1 '&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;'>
<!ENTITY e2 '&e1;&e1;&e1;&e1;&e1;&e1;&e1;&e1;&e1;&e1;'>
<!ENTITY e3 '&e2;&e2;&e2;&e2;&e2;&e2;&e2;&e2;&e2;&e2;'>
<!ENTITY e4 '&e3;&e3;&e3;&e3;&e3;&e3;&e3;&e3;&e3;&e3;'>
<!ENTITY e5 '&e4;&e4;&e4;&e4;&e4;&e4;&e4;&e4;&e4;&e4;'>
<!ENTITY e6 '&e5;&e5;&e5;&e5;&e5;&e5;&e5;&e5;&e5;&e5;'>
<!ENTITY e7 '&e6;&e6;&e6;&e6;&e6;&e6;&e6;&e6;&e6;&e6;'>
<!ENTITY e8 '&e7;&e7;&e7;&e7;&e7;&e7;&e7;&e7;&e7;&e7;'>
<!ENTITY e9 '&e8;&e8;&e8;&e8;&e8;&e8;&e8;&e8;&e8;&e8;'>
]>
<scene version='3.0.0'>
<string name='x' value='&e9;'/>
</scene>
