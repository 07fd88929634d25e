pbdr_sources += files(
  'grid.c',
  'grid_resample.c',
  'vdb_io.cpp',
  'vdb_scan.cpp',
  'vol_io.c',
)
