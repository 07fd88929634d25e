project('pbdr', ['c', 'cpp'],
  version : '0.2.0',
  license : 'MIT',
  meson_version : '>=1.0',
  default_options : ['c_std=c17', 'cpp_std=c++17', 'buildtype=release', 'warning_level=2',
                     'default_library=both', 'b_ndebug=if-release'])

cc = meson.get_compiler('c')
add_project_arguments('-D_GNU_SOURCE', '-Wno-unused-parameter', language : 'c')
# gcc only (clang builds the fuzz harnesses)
add_project_arguments(cc.get_supported_arguments('-Wno-format-truncation'), language : 'c')
if get_option('buildtype') == 'release'
  add_project_arguments('-march=x86-64-v3', '-fno-math-errno', '-fno-trapping-math', language : 'c')
endif

# scripts/fuzz: coverage instrumentation for libFuzzer everywhere; the
# harnesses themselves (tests/fuzz) link the fuzzer's main.
if get_option('fuzz')
  # (b_sanitize cannot express fuzzer-no-link, hence the plain argument)
  add_project_arguments('-fsanitize=' + 'fuzzer-no-link', language : ['c', 'cpp'])
endif

m_dep = cc.find_library('m', required : false)
thread_dep = dependency('threads')
embree_dep = dependency('embree', method : 'cmake')
exr_dep = dependency('OpenEXR')
# zlib: core/fileio.c sums what it writes; core/image.c compresses EXR chunks
# and checks compressed chunks itself; media/vdb_scan.cpp checks zlib blocks.
zlib_dep = dependency('zlib')
# JPEG, BMP, TGA, Radiance HDR and PNM textures through OpenImageIO, in a
# module of its own (core/image_oiio.cpp; libpbdr loads it when needed).
oiio_dep = dependency('OpenImageIO')
png_dep = dependency('libpng')
xml_dep = dependency('libxml-2.0')
# OpenVDB (media/vdb_io.cpp, in a module of its own: media/meson.build) has
# no pkg-config file; its headers need TBB's and Boost's.
cpp = meson.get_compiler('cpp')
# media/vdb_scan.cpp checks blosc blocks itself before OpenVDB reads them.
openvdb_dep = declare_dependency(dependencies : [cpp.find_library('openvdb'), dependency('tbb'),
                                                  dependency('boost'), dependency('Imath'),
                                                  dependency('blosc'), zlib_dep])

# MPI (Open MPI's libopenmpi-dev) for distributed optimisation; without it
# adjoint/distributed_single.c stands in (one process).
mpi_dep = dependency('mpi', language : 'c', required : get_option('mpi'))
mpirun = find_program('mpirun', 'mpiexec', required : false, disabler : false)

inc = include_directories('include', '.')
pbdr_sources = []
pbdr_objects = []  # objects built with their own flags (media/meson.build)
subdir('core')
subdir('media')
subdir('transport')
subdir('adjoint')

# dl: the run-time modules (core/module.h).
dl_dep = cc.find_library('dl', required : false)
pbdr_deps = [m_dep, thread_dep, embree_dep, exr_dep, zlib_dep, png_dep, xml_dep, dl_dep]
if mpi_dep.found()
  pbdr_deps += mpi_dep
endif
# libpbdr exports pbdr.h's functions (PBDR_API) and nothing else, so that
# programs and bindings cannot come to depend on internals
# (tests/test_abi.c checks the exported list): the C units are compiled with
# hidden visibility, and the version script hides the rest. (The C++ units
# are in the run-time modules, which keep the default visibility, as
# OpenVDB's headers instantiate templates whose statics must stay one with
# libopenvdb's: hidden copies crash in openvdb::initialize; their own
# version scripts export their entry points only.) Before 1.0 each minor
# version has its own ABI, hence
# a soname of major.minor.
libpbdr_map = meson.current_source_dir() / 'libpbdr.map'
libpbdr_soversion = '@0@.@1@'.format(meson.project_version().split('.')[0], meson.project_version().split('.')[1])
libpbdr = library('pbdr', pbdr_sources,
  objects : pbdr_objects,
  # the modules libpbdr loads at run time (core/module.h) are built with it
  link_depends : [image_oiio_module, vdb_module, libpbdr_map],
  include_directories : inc,
  dependencies : pbdr_deps,
  c_args : '-fvisibility=hidden',
  link_args : '-Wl,--version-script=' + libpbdr_map,
  version : meson.project_version(),
  soversion : libpbdr_soversion,
  install : true)
# Tests and tools link the static archive so they can reach internal symbols
# (hidden visibility only limits what the shared library exports).
libpbdr_static = libpbdr.get_static_lib()
pbdr_internal_dep = declare_dependency(link_with : libpbdr_static,
  include_directories : inc, dependencies : pbdr_deps)
# what a program linking either library needs built beside it (link_depends)
pbdr_modules = [image_oiio_module, vdb_module]
install_headers('include/pbdr.h')

pkg = import('pkgconfig')
pkg.generate(libpbdr, name : 'pbdr', description : 'physics-based differentiable renderer',
  subdirs : '.')

subdir('cli')
subdir('scenes')
subdir('python')
subdir('tests')
if get_option('fuzz')
  subdir('tests/fuzz')
endif
subdir('bench')
subdir('examples')
subdir('demos')
