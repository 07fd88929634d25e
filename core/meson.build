pbdr_sources += files(
  'abi.c',
  'context.c',
  'curve_io.c',
  'fileio.c',
  'image.c',
  'mesh_io.c',
  'mesh_serialized.c',
  'parallel.c',
  'xml.c',
  'distrib.c',
  'vecmath.c',
  'params.c',
  'spectrum.c',
)

# Run-time modules (core/module.h): code over large libraries that libpbdr
# opens on first use, from the build tree or from <libdir>/pbdr once installed.
pbdr_sources += files('module.c')
pbdr_module_install_dir = get_option('prefix') / get_option('libdir') / 'pbdr'
module_paths = configuration_data()
module_paths.set_quoted('PBDR_MODULE_BUILD_ROOT', meson.project_build_root())
module_paths.set_quoted('PBDR_MODULE_INSTALL_DIR', pbdr_module_install_dir)
# From a program's folder (<bindir>) to the modules' (<libdir>/pbdr), for a
# program linking the static library in a moved prefix; '' when either
# folder is given as an absolute path.
module_from_bin = ''
if not get_option('bindir').startswith('/') and not get_option('libdir').startswith('/')
  foreach part : get_option('bindir').split('/')
    if part not in ['', '.']
      module_from_bin = module_from_bin == '' ? '..' : module_from_bin / '..'
    endif
  endforeach
  module_from_bin = module_from_bin / get_option('libdir') / 'pbdr'
endif
module_paths.set_quoted('PBDR_MODULE_FROM_BINDIR', module_from_bin)
configure_file(output : 'module_paths.h', configuration : module_paths)

# JPEG, BMP, TGA, HDR and PNM images: a module that core/image.c loads when
# it first reads such a file (see core/image_oiio.h).
image_oiio_module = shared_module('pbdr-image-oiio', 'image_oiio.cpp',
  name_prefix : '',
  include_directories : inc,
  dependencies : oiio_dep,
  install : true,
  install_dir : pbdr_module_install_dir)
