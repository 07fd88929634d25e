pbdr_exe = executable('pbdr', 'pbdr.c',
  dependencies : pbdr_internal_dep,
  install : true)
