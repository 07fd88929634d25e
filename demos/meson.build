# Demos: programs that make a demo's data; each demo's `run` script drives
# build/cli/pbdr (see demos/cloud/run).
executable('demo-cloud-gen', 'cloud/gen.c', dependencies : pbdr_internal_dep)
executable('demo-cloud-compare', 'cloud/compare.c', dependencies : pbdr_internal_dep)
# The two-triangle toy problem of edge sampling (demos/triangles2d/run); its
# module is also compiled into the tests.
executable('demo-triangles2d', 'triangles2d/demo.c', 'triangles2d/tri2d.c', dependencies : pbdr_internal_dep)
# Vertex positions from six views (demos/shape/run).
executable('demo-shape', 'shape/shape.c', dependencies : pbdr_internal_dep)
# The texture demo (demos/texture/run): its data, and the texture and visibility
# metrics (texmetrics.c, also compiled into the tests).
executable('demo-texture-gen', 'texture/gen.c', dependencies : pbdr_internal_dep, link_with : scene_noise)
executable('demo-texture-compare', 'texture/compare.c', 'texture/texmetrics.c', dependencies : pbdr_internal_dep)
