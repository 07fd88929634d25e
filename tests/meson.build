test_sources = files(
  'test_main.c',
  'test_bad_input.c',
  'test_image.c',
  'test_mesh_io.c',
  'test_xml.c',
  'test_render.c',
  'test_bsdf.c',
  'test_volume.c',
  'test_grad.c',
  'test_grad_cli.c',
  'test_grad2.c',
  'grad_util.c',
  'test_vdb.c',
  'test_scene.c',
  'test_grid.c',
  'test_optimize.c',
  'test_examples.c',
)
pbdr_tests = executable('pbdr-tests', test_sources,
  dependencies : pbdr_internal_dep,
  c_args : ['-DPBDR_SOURCE_DIR="' + meson.project_source_root() + '"',
            '-DPBDR_BUILD_DIR="' + meson.project_build_root() + '"'])
test('pbdr-tests', pbdr_tests, timeout : 1200)
