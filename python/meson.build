# The Python package (ctypes over libpbdr, no compiled extension): copied
# into build/python/pbdr/ so that PYTHONPATH=build/python imports it from
# the build tree, and installed into the site directory of the Python that
# has NumPy (the PATH's python3 or the system's /usr/bin/python3), into the
# folder of its sys.path under the prefix (site_dir.py).
pymod = import('python')
fs = import('fs')
py = pymod.find_installation('python3', modules : ['numpy'], required : false)
if not py.found()
  py = pymod.find_installation('/usr/bin/python3', modules : ['numpy'], required : false)
endif
py_site_dir = ''
if py.found()
  py_site_dir = run_command(py, files('site_dir.py'), get_option('prefix'), check : true).stdout().strip()
  if py_site_dir == ''
    py_site_dir = py.get_install_dir(pure : true)
  endif
endif
subdir('pbdr')
