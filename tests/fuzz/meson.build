# libFuzzer harnesses (scripts/fuzz): only with -Dfuzz=true and clang, never
# in the default build. The whole library is then compiled with
# -fsanitize=fuzzer-no-link (see the top-level meson.build) for coverage.
fuzz_args = ['-fsanitize=fuzzer']
foreach name : ['xml', 'vol', 'mesh', 'exr', 'vdb']
  executable('fuzz_' + name, 'fuzz_' + name + '.c', 'fuzz_input.c',
    dependencies : pbdr_internal_dep, link_depends : pbdr_modules,
    c_args : fuzz_args, link_args : fuzz_args, link_language : 'cpp')
endforeach
executable('fuzz-seeds', 'fuzz_seeds.c', '../exr_craft.c', include_directories : include_directories('..'),
  dependencies : [pbdr_internal_dep, dependency('libjpeg')], link_depends : pbdr_modules, link_language : 'cpp')
