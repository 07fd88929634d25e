pbdr_sources += files(
  'grid.c',
  'grid_reg.c',
  'grid_resample.c',
  'vdb_scan.cpp',
  'vol_io.c',
)

# media/vdb_io.cpp is glue over OpenVDB's templates (the reading, writing and
# test-file code instantiates trees, I/O and samplers for several value
# types). Instrumented by ASan and UBSan it takes 8x its release time to
# compile, most of the sanitized build's CPU time, for code that mostly runs
# inside libopenvdb, which is not instrumented either way. The sanitized
# build therefore compiles this one file without instrumentation: the file
# structure check in front of it (vdb_scan.cpp) and everything it hands its
# data to (media/grid.c) stay instrumented, and ASan's allocator still sees
# its allocations.
vdb_io_args = []
if get_option('b_sanitize') != 'none'
  vdb_io_args += '-fno-sanitize=all'
endif
vdb_io_lib = static_library('pbdr-vdb-io', 'vdb_io.cpp',
  include_directories : inc,
  dependencies : [openvdb_dep, exr_dep],
  cpp_args : vdb_io_args,
  pic : true)
pbdr_objects += vdb_io_lib.extract_all_objects(recursive : false)
