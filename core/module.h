/* Parts of pbdr built as run-time modules: code over a large library that
 * most scenes never need (OpenVDB for .vdb grids, media/vdb_module.h;
 * OpenImageIO for JPEG/BMP/TGA/HDR/PNM images, core/image_oiio.h). Linked
 * into libpbdr, OpenVDB alone (with TBB and Boost) mapped 35 MB into every
 * process; as modules, a library is loaded (dlopen) the first time a scene
 * reads a file that needs it. A module calls nothing in libpbdr by name
 * (libpbdr exports only pbdr.h, and a program linking the static library
 * exports nothing), so it works the same beside either: what it needs from
 * libpbdr it gets as function pointers from its caller. */
#ifndef PBDR_CORE_MODULE_H
#define PBDR_CORE_MODULE_H

#include <stddef.h>

typedef struct module_spec {
    const char *env;        /* environment variable naming the module's file: when set, only that file is tried */
    const char *file;       /* file name, installed in <libdir>/pbdr/ */
    const char *build_path; /* the build tree's copy, relative to the build root */
    const char *entry;      /* the symbol looked up */
} module_spec;

/* Opens a module and returns its entry point, or NULL with why (a message
 * naming every file tried and why each failed). The file is $env when that
 * is set; otherwise the build tree's copy when the code calling this (libpbdr
 * or a program linking it statically) lies in the build tree it was built
 * in, else <that code's folder>/pbdr/<file> (libpbdr.so installed or moved
 * with its modules), else the configured <libdir>/pbdr/<file>. Opened once
 * per call: callers cache the result (pthread_once). */
void *module_open(const module_spec *spec, char *why, size_t why_size);

#endif
