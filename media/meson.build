# TEMPORARY: the stub stands in until grid.c / vol_io.c / vdb_io.cpp land.
pbdr_sources += files(
  'zz_grid_stub_temporary.c',
)
