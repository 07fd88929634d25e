/* Mitsuba 3 XML scene files, parsed into a tree of plugin nodes.
 *
 * This module knows the file format (tags, attributes, <default>, $name
 * substitution, <ref>, transforms, value syntax); it does not know what a
 * "diffuse" BSDF is. The scene builder in transport/ walks the tree and asks
 * for each plugin's parameters through an xml_query, which remembers which
 * properties were read, so that anything the builder did not ask for is
 * reported (file:line) instead of silently ignored. */
#ifndef PBDR_CORE_XML_H
#define PBDR_CORE_XML_H

#include <stddef.h>
#include <stdint.h>

#include "context.h"

/* Upper bounds enforced by the parser (bad-input protection). */
#define XML_MAX_FILE_BYTES ((size_t)256 << 20)
#define XML_MAX_DEPTH 64
#define XML_MAX_VALUE_BYTES ((size_t)1 << 20) /* one attribute after substitution */

typedef enum xml_prop_type {
    XML_PROP_FLOAT,     /* <float>                  -> number */
    XML_PROP_INTEGER,   /* <integer>                -> integer (also readable as float) */
    XML_PROP_BOOLEAN,   /* <boolean> true/false     -> integer 0/1 */
    XML_PROP_STRING,    /* <string>                 -> string */
    XML_PROP_RGB,       /* <rgb value="r,g,b"> or one value -> vec */
    XML_PROP_SPECTRUM,  /* <spectrum value="v">: only a single uniform value is
                           supported ("wavelength:value" lists are an error) -> vec (v,v,v) */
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
    double vec[3];       /* RGB, SPECTRUM, POINT, VECTOR */
    double matrix[16];   /* TRANSFORM: row-major 4x4, column-vector convention (p' = M p) */
} xml_prop;

typedef struct xml_node xml_node;

/* A child object: a nested plugin (<bsdf>, <emitter>, <texture>, ...) or a
 * <ref id=...> to a node declared elsewhere. */
typedef struct xml_child {
    char *name;      /* the child's name attribute (e.g. "interior", "reflectance"), or NULL */
    xml_node *node;  /* for refs: the referenced node (not owned by this child) */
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
    const char *file;   /* the file the element came from (owned by the document) */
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
    char *base_dir;      /* folder that relative file names are resolved against */
    int version_major, version_minor, version_patch;
    /* ... private arena of nodes follows in the implementation */
    void *priv;
} xml_document;

/* Parses a scene file. defines override <default> values and supply $names
 * (Mitsuba's -D). Errors: "FILE:LINE: message" for malformed XML, unknown tags,
 * missing or bad attributes, unparsable or non-finite numbers, undefined $name,
 * undefined or duplicate ids, a <ref> to an object of the wrong tag, version
 * missing or below 2.0, cyclic refs, nesting deeper than XML_MAX_DEPTH. */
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

/* rgb / spectrum / float (as a gray value) into out[3]; returns 1 if present. */
int xml_color(xml_query *q, const char *name, const double def[3], double out[3]);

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

/* Resolves a file-name parameter against the document's base_dir (caller frees). */
char *xml_resolve_path(const xml_document *doc, const char *name);

#endif
