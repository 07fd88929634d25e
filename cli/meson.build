pbdr_exe = executable('pbdr', 'pbdr.c', 'optimize.c',
  dependencies : pbdr_internal_dep,
  install : true)
