pbdr_py_sources = ['__init__.py', '_lib.py', 'torch.py']
foreach f : pbdr_py_sources
  fs.copyfile(f)
endforeach
# The build tree's copy loads the build tree's library; the installed copy
# loads the installed one by its soname.
libpbdr_soname = 'libpbdr.so.' + libpbdr_soversion
build_config = configuration_data()
build_config.set('LIBRARY', '"' + (meson.project_build_root() / 'libpbdr.so') + '"')
configure_file(input : '_config.py.in', output : '_config.py', configuration : build_config)
if py.found()
  install_config = configuration_data()
  install_config.set('LIBRARY', '"' + (get_option('prefix') / get_option('libdir') / libpbdr_soname) + '"')
  installed_config = configure_file(input : '_config.py.in', output : '_config_installed.py',
                                    configuration : install_config)
  install_data(pbdr_py_sources, install_dir : py_site_dir / 'pbdr')
  install_data(installed_config, install_dir : py_site_dir / 'pbdr', rename : '_config.py')
endif
