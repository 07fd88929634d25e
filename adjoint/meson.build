pbdr_sources += files(
  'adam.c',
  'api.c',
  'fd.c',
  'grad_io.c',
  'loss.c',
  'optimize.c',
  'prb.c',
  'scatter.c',
)
