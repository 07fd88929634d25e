test_sources = files(
  'test_main.c',
  'test_bad_input.c',
  'test_faults.c',
  'test_crash_safety.c',
  'test_image.c',
  'test_image_formats.c',
  'test_exr_integrity.c',
  # EXR files with hand-made chunks (also used by tests/fuzz/fuzz_seeds.c)
  'exr_craft.c',
  'test_verified_writes.c',
  'test_mesh_io.c',
  'test_xml.c',
  'test_xml_include.c',
  'test_xml_upgrade.c',
  'test_spectrum.c',
  'test_render.c',
  'test_bsdf.c',
  'test_bsdf_grad.c',
  # shared BSDF checks: sampling against quadrature and chi-square (bsdf_check.c handles
  # Dirac and null lobes; bsdf_quadrature.c is the older non-Dirac variant test_bsdf.c and
  # test_bsdf_plastic.c use)
  'bsdf_check.c',
  'bsdf_quadrature.c',
  'test_bsdf_composite.c',
  'test_bsdf_plastic.c',
  'test_bsdf_principled.c',
  'test_bsdf_hair.c',
  'test_volume.c',
  'test_density_drt.c',
  'test_grad.c',
  'test_grad_cli.c',
  'test_grad2.c',
  'test_grad_step.c',
  'grad_util.c',
  'test_vdb.c',
  'test_scene.c',
  'shape_util.c',
  'test_shapes.c',
  'test_curves.c',
  'test_grid.c',
  'test_optimize.c',
  'test_optimize_reg.c',
  'test_checkpoint.c',
  # reads checkpoints for test_optimize.c and test_checkpoint.c
  'checkpoint_util.c',
  'test_distributed.c',
  'mpi_util.c',
  'test_examples.c',
  'test_filters.c',
  'test_corpus.c',
  'test_triangles2d.c',
  # the two-triangle toy problem's module, tested here and run by demos/triangles2d
  '../demos/triangles2d/tri2d.c',
  'test_boundary.c',
  'test_edge_tree.c',
  'test_lights.c',
  'test_grad_emitters.c',
  'test_texture.c',
  'test_moving.c',
  'test_texture_demo.c',
  'test_abi.c',
  'test_modules.c',
  'test_python.c',
  # the texture demo's metrics (texture error, texel visibility)
  '../demos/texture/texmetrics.c',
)
test_args = ['-DPBDR_SOURCE_DIR="' + meson.project_source_root() + '"',
             '-DPBDR_BUILD_DIR="' + meson.project_build_root() + '"']
# The Python tests run the Python that has NumPy (python/meson.build).
if py.found()
  test_args += '-DPBDR_PYTHON="' + py.full_path() + '"'
endif
# The MPI tests start mpirun; without MPI they skip, saying why.
if mpi_dep.found() and mpirun.found()
  test_args += '-DPBDR_MPIRUN="' + mpirun.full_path() + '"'
  executable('pbdr-mpi-check', 'mpi_check.c', dependencies : pbdr_internal_dep)
endif
# A program built against older options and stats structs, linked with the
# shared library as a user's program is (test_abi.c runs it).
executable('pbdr-abi-old', 'abi_old_program.c',
  include_directories : include_directories('../include'),
  link_with : libpbdr)
# libjpeg writes and decodes the JPEG files of test_image_formats.c.
pbdr_tests = executable('pbdr-tests', test_sources,
  dependencies : [pbdr_internal_dep, dependency('libjpeg')],
  link_depends : pbdr_modules,
  c_args : test_args)
test('pbdr-tests', pbdr_tests, timeout : 1200)
