pbdr_exe = executable('pbdr', 'pbdr.c', 'optimize.c',
  dependencies : pbdr_internal_dep,
  link_depends : pbdr_modules,
  install : true)
