pbdr_sources += files(
  'grid.c',
  'vdb_io.cpp',
  'vol_io.c',
)
