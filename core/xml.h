/* Mitsuba 3 XML scene files, parsed into a tree of plugin nodes.
 *
 * This module knows the file format (tags, attributes, <default>, $name
 * substitution, <ref>, transforms, value syntax, <include>, <path>, spectra);
 * it does not know what a "diffuse" BSDF is. The scene builder in transport/
 * walks the tree and asks for each plugin's parameters through an xml_query,
 * which remembers which properties were read, so that anything the builder
 * did not ask for is reported (file:line) instead of silently ignored. */
#ifndef PBDR_CORE_XML_H
#define PBDR_CORE_XML_H

#include <stddef.h>
#include <stdint.h>

#include "context.h"
#include "spectrum.h"

/* Upper bounds enforced by the parser (bad-input protection). */
#define XML_MAX_FILE_BYTES ((size_t)256 << 20) /* a scene file and all it includes (XML and spectrum files) */
#define XML_MAX_DEPTH 64                       /* element nesting, counted through <include>s */
#define XML_MAX_VALUE_BYTES ((size_t)1 << 20)  /* one attribute after substitution */
#define XML_MAX_INCLUDE_DEPTH 15               /* files included by included files (Mitsuba's limit) */
#define XML_MAX_INCLUDES 4096                  /* <include> elements read for one document */

typedef enum xml_prop_type {
    XML_PROP_FLOAT,     /* <float>                  -> number */
    XML_PROP_INTEGER,   /* <integer>                -> integer (also readable as float) */
    XML_PROP_BOOLEAN,   /* <boolean> true/false     -> integer 0/1 */
    XML_PROP_STRING,    /* <string>                 -> string */
    XML_PROP_RGB,       /* <rgb value="r,g,b"> or one value -> vec */
    XML_PROP_SPECTRUM,  /* <spectrum value="v">, value="wavelength:value, ...", filename="x.spd"
                           or <spectrum type="blackbody"> -> spectrum (as written: its colour
                           depends on its use, see xml_color) */
    XML_PROP_POINT,     /* <point x= y= z=> or value="x,y,z" -> vec */
    XML_PROP_VECTOR,    /* <vector ...> -> vec */
    XML_PROP_TRANSFORM  /* <transform> -> matrix */
} xml_prop_type;

typedef struct xml_prop {
    char *name;
    xml_prop_type type;
    int line;            /* line of the property's element */
    int used;            /* set by xml_query accessors */
    double number;       /* FLOAT, INTEGER, BOOLEAN */
    char *string;        /* STRING */
    double vec[3];       /* RGB, POINT, VECTOR */
    double matrix[16];   /* TRANSFORM: row-major 4x4, column-vector convention (p' = M p) */
    spectrum spectrum;   /* SPECTRUM (its arrays are owned by the document) */
} xml_prop;

typedef struct xml_node xml_node;

/* A child object: a nested plugin (<bsdf>, <emitter>, <texture>, ...) or a
 * <ref id=...> to a node declared elsewhere. */
typedef struct xml_child {
    char *name;      /* the child's name attribute (e.g. "interior", "reflectance"), or NULL */
    xml_node *node;  /* for refs: the referenced node (not owned by this child) */
    const char *file; /* file of the nested element or of the <ref> (owned by the document); an
                        included file's objects are children of the element that includes them */
    int line;        /* line of the nested element or of the <ref> */
    int is_ref;
} xml_child;

struct xml_node {
    char *tag;          /* "scene", "shape", "bsdf", "emitter", "sensor", "film",
                           "rfilter", "sampler", "integrator", "texture", "medium",
                           "phase", "volume" */
    char *type;         /* the type attribute, e.g. "diffuse" (NULL for <scene>) */
    char *id;           /* the id attribute, or NULL */
    char *name;         /* the name attribute of a nested object, or NULL */
    const char *file;   /* the file the element came from: the scene or an included file (owned by the document) */
    int line;
    xml_prop *props;
    size_t prop_count;
    xml_child *children; /* in document order */
    size_t child_count;
    int used;            /* set by the scene builder when it instantiated the node */
    void *object;        /* the built object, set by the scene builder (refs share it) */
};

typedef struct xml_define {
    const char *name;
    const char *value;
} xml_define;

typedef struct xml_document {
    xml_node *root;      /* the <scene> node */
    char *file;          /* the path given to xml_parse_file, or "<string>" */
    char *base_dir;      /* the scene file's folder (xml_parse_string: the base_dir given) */
    char **search_path;  /* folders where xml_resolve_path looks, in order: the <path> folders of the
                            scene file (the last one first), then base_dir */
    size_t search_path_count;
    int version_major, version_minor, version_patch;
    /* ... private arena of nodes follows in the implementation */
    void *priv;
} xml_document;

/* Parses a scene file. defines override <default> values and supply $names
 * (Mitsuba's -D). Errors: "FILE:LINE: message" for malformed XML, unknown tags,
 * missing or bad attributes, unparsable or non-finite numbers, undefined $name,
 * undefined or duplicate ids, a <ref> to an object of the wrong tag, a
 * missing version, cyclic refs, nesting deeper than XML_MAX_DEPTH, bad
 * spectra, missing or cyclic includes, missing <path> folders; FILE is the
 * file where the problem is (an included file for an error inside it).
 *
 * A file older than version 2.0 is upgraded as Mitsuba 3's parser upgrades
 * it (upgrade_from_v1 in src/core/parser.cpp), object by object according to
 * the version of the file it is written in: property and child names from
 * camelCase to underscore_case ("toWorld" -> "to_world"), a diffuse BSDF's
 * diffuse_reflectance to reflectance, uoffset / voffset / uscale / vscale to
 * the transform to_uv = scale(uscale, vscale, 1) translate(uoffset, voffset, 0),
 * and (as Mitsuba 3 before 3.6 did) <lookAt> to <lookat>. An included <scene>
 * without a version is not upgraded.
 *
 * Includes and search paths follow Mitsuba 3 (src/core/parser.cpp and the
 * FileResolver of its Python loader):
 *  - <include filename> puts the including file's folder in front of the
 *    search path, looks the name up along it, and reads the included file
 *    with that search path; the included file (a <scene>, whose objects join
 *    the including element at the include's place in document order, or one
 *    object, named by the include's name attribute) shares the defines, ids
 *    and refs of the whole document: a <default> in it counts from there on,
 *    in every file. An included object needs a version attribute, an
 *    included <scene> may lack one (Mitsuba before 3.6 read it without);
 *  - <path value> (only directly inside a <scene>) is looked up next to its
 *    file, then along the search path, must be an existing folder, and goes
 *    to the front of the search path; the <path>s of an included file count
 *    only while that file (and what it includes) is read;
 *  - spectrum files are looked up along the search path at that point; every
 *    other file name (meshes, images, grids) is looked up by
 *    xml_resolve_path, along the search path of the finished document.
 * Unlike Mitsuba, the current working directory is not on the search path,
 * so a scene loads the same from wherever it is loaded. */
pbdr_status xml_parse_file(pbdr_context *ctx, const char *path, const xml_define *defines,
                           size_t define_count, xml_document *doc);

/* As xml_parse_file, from a string; file names resolve against base_dir (NULL: "."). */
pbdr_status xml_parse_string(pbdr_context *ctx, const char *text, const char *base_dir,
                             const xml_define *defines, size_t define_count, xml_document *doc);

void xml_document_free(xml_document *doc);

/* ---- reading a node's parameters ---------------------------------------- */

/* A query over one node. The first error sticks in status (and in ctx); later
 * calls then return their defaults, so a builder can read every parameter and
 * check status once. */
typedef struct xml_query {
    pbdr_context *ctx;
    const xml_document *doc;
    xml_node *node;
    pbdr_status status;
} xml_query;

xml_query xml_query_begin(pbdr_context *ctx, const xml_document *doc, xml_node *node);

/* Whether the node has a property of that name (does not mark it used). */
int xml_has(const xml_query *q, const char *name);

/* Typed accessors: return the property's value, or def when absent. A property
 * of an incompatible type is an error naming file:line, the plugin, the
 * parameter and the expected type. Integers are accepted where floats are
 * expected; a float with a fractional part where an integer is expected is an
 * error. */
double xml_float(xml_query *q, const char *name, double def);
int64_t xml_int(xml_query *q, const char *name, int64_t def);
int xml_bool(xml_query *q, const char *name, int def);
const char *xml_string(xml_query *q, const char *name, const char *def);

/* rgb / spectrum / float (as a gray value) into out[3]; returns 1 if present.
 * A <spectrum> becomes linear sRGB as Mitsuba 3's RGB variants convert it
 * (spectrum.h), for which it matters what the colour is: every colour of an
 * <emitter> is emitted light (Mitsuba's emitters read all theirs with
 * get_emissive_texture), any other is an unbounded quantity (eta, k, a
 * medium's coefficients). A black body is light only: elsewhere it is an
 * error. */
int xml_color(xml_query *q, const char *name, const double def[3], double out[3]);

/* As xml_color, for a reflectance (on any node): a spectrum is lit by D65 and
 * its colour clamped to [0, 1] as Mitsuba clamps it; an out-of-range rgb or
 * float is returned as it is, for the caller to refuse. */
int xml_reflectance(xml_query *q, const char *name, const double def[3], double out[3]);

/* point / vector into out[3]; returns 1 if present. */
int xml_vec3(xml_query *q, const char *name, const double def[3], double out[3]);

/* A <transform> into out (row-major 4x4, identity when absent); returns 1 if present. */
int xml_transform(xml_query *q, const char *name, double out[16]);

/* Like xml_string but the value must be one of the NULL-terminated choices;
 * returns its index (or the index of def). */
int xml_enum(xml_query *q, const char *name, const char *const *choices, const char *def);

/* Records an error about this node ("FILE:LINE: <tag> '<type>': message") in
 * q->status / ctx unless one is already recorded; returns q->status. */
pbdr_status xml_query_fail(xml_query *q, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Ends the query: any property the builder did not read is an error
 * ("FILE:LINE: <tag> '<type>' has no parameter 'NAME'"). Returns q->status. */
pbdr_status xml_query_end(xml_query *q);

/* The path of a file-name parameter (caller frees): an absolute name as it
 * is, else the first folder of doc->search_path that holds the name; a name
 * found nowhere is joined to base_dir, so that the caller's error names the
 * file where the scene's folder would hold it. NULL only when out of memory. */
char *xml_resolve_path(const xml_document *doc, const char *name);

#endif
