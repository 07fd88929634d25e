# Benchmarks link the static archive to reach the internal scene and walker.
executable('bench-primal', 'primal_rays.c', dependencies : pbdr_internal_dep)
executable('bench-volume', 'volume.c', dependencies : pbdr_internal_dep)
executable('bench-grad', 'grad.c', dependencies : pbdr_internal_dep)
