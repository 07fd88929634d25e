<scene version='3.0.0'>

<shap type='sphere'/>
</scene>
