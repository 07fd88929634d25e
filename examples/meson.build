# Built against the public header and the shared library only.
executable('example-render-scene', 'render_scene.c',
  include_directories : include_directories('../include'),
  link_with : libpbdr)
executable('example-fit-albedo', 'fit_albedo.c',
  include_directories : include_directories('../include'),
  link_with : libpbdr)
