pbdr_sources += files(
  'loss.c',
  'prb.c',
  'scatter.c',
)
