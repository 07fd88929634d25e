# Demos: programs that make a demo's data; each demo's `run` script drives
# build/cli/pbdr (see demos/cloud/run).
executable('demo-cloud-gen', 'cloud/gen.c', dependencies : pbdr_internal_dep)
executable('demo-cloud-compare', 'cloud/compare.c', dependencies : pbdr_internal_dep)
executable('demo-shape', 'shape/shape.c', dependencies : pbdr_internal_dep)
