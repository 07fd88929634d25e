pbdr_sources += files(
  'api.c',
  'fd.c',
  'grad_io.c',
  'loss.c',
  'prb.c',
  'scatter.c',
)
