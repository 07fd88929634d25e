# Benchmarks link the static archive to reach the internal scene and walker.
bench_util = static_library('bench-util', 'bench_util.c')
foreach b : [['bench-primal', 'primal_rays.c'], ['bench-volume', 'volume.c'], ['bench-grad', 'grad.c'],
             ['bench-accuracy', 'accuracy.c'], ['bench-boundary', 'boundary.c'], ['bench-moving', 'moving.c']]
  executable(b[0], b[1], dependencies : pbdr_internal_dep, link_with : [bench_util, scene_noise],
    include_directories : include_directories('..'))
endforeach
# The all-reduce alone (bench/mpi.sh), in builds with MPI.
if mpi_dep.found()
  executable('bench-allreduce', 'allreduce.c', dependencies : pbdr_internal_dep, link_with : bench_util,
    include_directories : include_directories('..'))
endif
