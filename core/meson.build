pbdr_sources += files(
  'context.c',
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
