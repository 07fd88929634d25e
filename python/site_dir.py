"""Prints the directory of sys.path under the given install prefix where
this Python looks for packages (Debian's /usr/local/lib/python3.X/dist-packages
for /usr/local, /usr/lib/python3/dist-packages for /usr), or nothing when
none lies under it. python/meson.build installs the package there: meson's
own choice for Debian's Python with prefix /usr/local is a folder that
Python never reads."""
import os
import sys

prefix = os.path.abspath(sys.argv[1])
for path in sys.path:
    if path.endswith("-packages") and os.path.abspath(path).startswith(prefix + os.sep):
        print(path)
        break
