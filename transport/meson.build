pbdr_sources += files(
  'api.c',
  'bsdf.c',
  'camera.c',
  'edges.c',
  'emitter.c',
  'geometry.c',
  'medium.c',
  'path.c',
  'render.c',
  'scene_load.c',
  'texture.c',
)
