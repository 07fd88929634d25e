pbdr_sources += files(
  'adam.c',
  'api.c',
  'boundary.c',
  'carve.c',
  'edge_tree.c',
  'fd.c',
  'film_adjoint.c',
  'grad_io.c',
  'interface.c',
  'loss.c',
  'moving.c',
  'optimize.c',
  'prb.c',
  'scatter.c',
  'step.c',
)
pbdr_sources += files(mpi_dep.found() ? 'distributed_mpi.c' : 'distributed_single.c')
