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

# JPEG, BMP, TGA, HDR and PNM images: a module that core/image.c loads when
# it first reads such a file (see core/image_oiio.h), from the build tree or
# from <libdir>/pbdr once installed.
image_oiio_install_dir = get_option('prefix') / get_option('libdir') / 'pbdr'
image_oiio_module = shared_module('pbdr-image-oiio', 'image_oiio.cpp',
  name_prefix : '',
  include_directories : inc,
  dependencies : oiio_dep,
  install : true,
  install_dir : image_oiio_install_dir)
image_oiio_paths = configuration_data()
image_oiio_paths.set_quoted('PBDR_OIIO_MODULE_BUILD', meson.current_build_dir() / 'pbdr-image-oiio.so')
image_oiio_paths.set_quoted('PBDR_OIIO_MODULE_INSTALL', image_oiio_install_dir / 'pbdr-image-oiio.so')
configure_file(output : 'image_oiio_paths.h', configuration : image_oiio_paths)
