pbdr_sources += files(
  'grid.c',
  'grid_resample.c',
  'vdb_io.cpp',
  'vol_io.c',
)
