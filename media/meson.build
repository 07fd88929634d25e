pbdr_sources += files(
  'grid.c',
  'grid_reg.c',
  'grid_resample.c',
  'vdb_module.c',
  'vol_io.c',
)

# .vdb files: the module pbdr-vdb.so (media/vdb_module.h), which
# media/vdb_module.c opens the first time a .vdb file is read or written, so
# that scenes without one never map OpenVDB, TBB and Boost (35 MB of a
# surface render's 42 MB peak RSS when they were linked into libpbdr).
#
# media/vdb_io.cpp is glue over OpenVDB's templates (the reading, writing and
# test-file code instantiates trees, I/O and samplers for several value
# types). Instrumented by ASan and UBSan it takes 8x its release time to
# compile, most of the sanitized build's CPU time, for code that mostly runs
# inside libopenvdb, which is not instrumented either way. The sanitized
# build therefore compiles this one file without instrumentation: the file
# structure check in front of it (vdb_scan.cpp) and everything it hands its
# data to (media/grid.c) stay instrumented, and ASan's allocator still sees
# its allocations (the module is opened by an instrumented program, whose
# ASan runtime is loaded first).
vdb_io_args = []
if get_option('b_sanitize') != 'none'
  vdb_io_args += '-fno-sanitize=all'
endif
vdb_io_lib = static_library('pbdr-vdb-io', 'vdb_io.cpp',
  include_directories : inc,
  dependencies : openvdb_dep,
  cpp_args : vdb_io_args,
  pic : true)
# The module exports its entry point only (vdb_module.map) and calls nothing
# in libpbdr by name; --no-undefined checks the latter where the linker can
# (a sanitized build leaves the sanitizer runtime's symbols to the program).
vdb_module_map = meson.current_source_dir() / 'vdb_module.map'
vdb_module_link_args = ['-Wl,--version-script=' + vdb_module_map]
if get_option('b_sanitize') == 'none' and not get_option('fuzz')
  vdb_module_link_args += '-Wl,--no-undefined'
endif
vdb_module = shared_module('pbdr-vdb', 'vdb_scan.cpp',
  name_prefix : '',
  link_whole : vdb_io_lib,
  include_directories : inc,
  dependencies : openvdb_dep,
  link_args : vdb_module_link_args,
  link_depends : vdb_module_map,
  install : true,
  install_dir : pbdr_module_install_dir)
