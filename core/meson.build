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
configure_file(output : 'module_paths.h', configuration : module_paths)

# JPEG, BMP, TGA, HDR and PNM images: a module that core/image.c loads when
# it first reads such a file (see core/image_oiio.h).
image_oiio_module = shared_module('pbdr-image-oiio', 'image_oiio.cpp',
  name_prefix : '',
  include_directories : inc,
  dependencies : oiio_dep,
  install : true,
  install_dir : pbdr_module_install_dir)
