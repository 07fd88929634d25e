/* Mitsuba 3 XML scene files -> a tree of xml_nodes (see xml.h).
 *
 * libxml2 only tokenises; every rule of the scene format lives here and
 * follows Mitsuba 3's src/core/xml.cpp:
 *  - each attribute value has its $names substituted before the element is
 *    interpreted; at every '$' the longest defined name that follows is used
 *    (Mitsuba replaces longer names first), and a '$' that matches no name is
 *    an error;
 *  - defines come from the caller (-D) and from <default> elements, which
 *    count from where they appear onwards and never override a -D value;
 *  - <ref id> may name an object defined earlier or later in the file (Mitsuba
 *    resolves references after parsing); <alias id as> needs id defined earlier;
 *  - transform operations compose as M = op * M in document order;
 *  - booleans are "true"/"false" in any letter case, nothing else;
 *  - <include> and <path> follow the search-path rules described in xml.h;
 *    an included file is parsed into the same document (one set of defines,
 *    ids and refs), its elements at the depth of the <include>;
 *  - a <spectrum> is kept as written; xml_color converts it, knowing its use;
 *  - a file older than version 2.0 is upgraded as it is read, as Mitsuba 3's
 *    parser does (src/core/parser.cpp, upgrade_from_v1): see upgrade_v1_name
 *    and upgrade_v1_node.
 * Everything is checked, so a bad file fails with "FILE:LINE: message". */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* strtod_l */
#endif
#include "xml.h"

#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <locale.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include <libxml/parser.h>
#include <libxml/tree.h>
#include <libxml/xmlerror.h>

#include "fileio.h"

/* ---- document storage --------------------------------------------------- */

/* Every node of a document is one allocation; the node comes first so that an
 * xml_node pointer is also a node_slot pointer. */
typedef struct node_slot {
    xml_node node;
    int mark; /* cycle check: 0 not seen, 1 on the current path, 2 finished */
} node_slot;

typedef struct xml_store {
    node_slot **slots;
    size_t count, cap;
    char **files; /* the names of the included files (node and child file pointers point here) */
    size_t file_count, file_cap;
} xml_store;

/* ---- parser state ------------------------------------------------------- */

typedef struct define_entry {
    char *name, *value;
    size_t name_len, value_len;
} define_entry;

typedef struct id_entry { /* open-addressing hash table slot (id == NULL: empty) */
    char *id;
    xml_node *node;
    const char *file;
    int line;
} id_entry;

typedef struct pending_ref { /* a <ref> resolved once the whole document is read */
    xml_node *owner;
    size_t child;
    char *id;
    const char *file;
    int line;
} pending_ref;

/* An ordered list of folders (Mitsuba's FileResolver): a name resolves to the
 * first folder that holds it. */
typedef struct search_list {
    char **dirs;
    size_t count;
} search_list;

/* A file being read, for include cycles: the name it was opened by and its
 * canonical path. */
typedef struct open_file {
    const char *name;
    char *real;
} open_file;

typedef struct parser {
    pbdr_context *ctx;
    xml_document *doc;
    xml_store *store;
    const char *file;       /* the file being read (owned by the document) */
    const char *dir;        /* its folder */
    const xmlNode *scene;   /* its root element when that is a <scene>, else NULL */
    search_list search;     /* the search path as it stands at this point of the document */
    open_file open[XML_MAX_INCLUDE_DEPTH + 1]; /* the scene file and the includes being read */
    int open_count;
    int include_depth;      /* includes enclosing the file being read */
    int upgrade_v1;         /* the file being read is older than version 2.0 (its names are upgraded) */
    size_t include_count;   /* <include>s read so far */
    size_t bytes_read;      /* of every file read so far, against XML_MAX_FILE_BYTES */
    locale_t c_locale; /* numbers are parsed in the "C" locale whatever the host set */
    define_entry *defines;
    size_t define_count, define_cap;
    id_entry *ids;
    size_t id_count, id_cap;
    pending_ref *refs;
    size_t ref_count, ref_cap;
} parser;

/* ---- the tags of the format --------------------------------------------- */

typedef enum tag_kind {
    TAG_SCENE, TAG_OBJECT, TAG_PROPERTY, TAG_TRANSFORM_OP,
    TAG_REF, TAG_DEFAULT, TAG_ALIAS, TAG_INCLUDE, TAG_PATH
} tag_kind;

typedef enum transform_op { OP_TRANSLATE, OP_ROTATE, OP_SCALE, OP_MATRIX, OP_LOOKAT } transform_op;

#define MAX_ATTRS 5

typedef struct tag_info {
    const char *name;
    tag_kind kind;
    int sub;                        /* xml_prop_type or transform_op */
    const char *attrs[MAX_ATTRS];   /* the attributes the tag accepts */
} tag_info;

static const tag_info tag_table[] = {
    {"scene", TAG_SCENE, 0, {"version"}},
    {"shape", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"bsdf", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"emitter", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"sensor", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"film", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"rfilter", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"sampler", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"integrator", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"texture", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"medium", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"phase", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"volume", TAG_OBJECT, 0, {"type", "id", "name"}},
    {"float", TAG_PROPERTY, XML_PROP_FLOAT, {"name", "value"}},
    {"integer", TAG_PROPERTY, XML_PROP_INTEGER, {"name", "value"}},
    {"boolean", TAG_PROPERTY, XML_PROP_BOOLEAN, {"name", "value"}},
    {"string", TAG_PROPERTY, XML_PROP_STRING, {"name", "value"}},
    {"rgb", TAG_PROPERTY, XML_PROP_RGB, {"name", "value"}},
    {"spectrum", TAG_PROPERTY, XML_PROP_SPECTRUM, {"name", "value", "filename"}},
    {"point", TAG_PROPERTY, XML_PROP_POINT, {"name", "value", "x", "y", "z"}},
    {"vector", TAG_PROPERTY, XML_PROP_VECTOR, {"name", "value", "x", "y", "z"}},
    {"transform", TAG_PROPERTY, XML_PROP_TRANSFORM, {"name"}},
    {"translate", TAG_TRANSFORM_OP, OP_TRANSLATE, {"value", "x", "y", "z"}},
    {"rotate", TAG_TRANSFORM_OP, OP_ROTATE, {"value", "x", "y", "z", "angle"}},
    {"scale", TAG_TRANSFORM_OP, OP_SCALE, {"value", "x", "y", "z"}},
    {"matrix", TAG_TRANSFORM_OP, OP_MATRIX, {"value"}},
    {"lookat", TAG_TRANSFORM_OP, OP_LOOKAT, {"origin", "target", "up"}},
    {"ref", TAG_REF, 0, {"id", "name"}},
    {"default", TAG_DEFAULT, 0, {"name", "value"}},
    {"alias", TAG_ALIAS, 0, {"id", "as"}},
    {"include", TAG_INCLUDE, 0, {"filename", "name"}},
    {"path", TAG_PATH, 0, {"value"}},
};

/* One element's attributes after substitution, indexed like tag_info.attrs. */
typedef struct attr_values {
    char *v[MAX_ATTRS];
} attr_values;

/* ---- small helpers ------------------------------------------------------ */

static pbdr_status fail_at(parser *p, int line, pbdr_status st, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static pbdr_status fail_at(parser *p, int line, pbdr_status st, const char *fmt, ...)
{
    char msg[PBDR_ERROR_SIZE];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return pbdr_fail(p->ctx, st, "%s:%d: %s", p->file, line, msg);
}

static pbdr_status out_of_memory(parser *p)
{
    return pbdr_fail(p->ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory while parsing", p->file);
}

static int line_of(const xmlNode *n)
{
    long line = xmlGetLineNo(n);
    return line > 0 && line < INT_MAX ? (int)line : 0;
}

static const char *el_name(const xmlNode *el)
{
    return (const char *)el->name;
}

/* Grows *items so that it holds at least need elements. */
static int reserve(void **items, size_t *cap, size_t need, size_t size)
{
    if (need <= *cap)
        return 1;
    size_t n = *cap ? *cap : 8;
    while (n < need)
        n *= 2;
    void *grown = realloc(*items, n * size);
    if (!grown)
        return 0;
    *items = grown;
    *cap = n;
    return 1;
}

/* For arrays whose capacity is not stored (xml_node props / children): the
 * capacity is always 0 or a power of two >= 4, so it follows from the count. */
static int reserve_one_more(void **items, size_t count, size_t size)
{
    size_t cap = 0;
    if (count > 0)
        for (cap = 4; cap < count; cap *= 2) {}
    return reserve(items, &cap, count + 1, size);
}

static const tag_info *find_tag(const char *name)
{
    for (size_t i = 0; i < sizeof tag_table / sizeof tag_table[0]; i++)
        if (strcmp(tag_table[i].name, name) == 0)
            return &tag_table[i];
    return NULL;
}

static int attr_index(const tag_info *t, const char *name)
{
    for (int i = 0; i < MAX_ATTRS && t->attrs[i]; i++)
        if (strcmp(t->attrs[i], name) == 0)
            return i;
    return -1;
}

/* The value of an attribute; empty values count as absent (as in Mitsuba). */
static const char *attr_get(const tag_info *t, const attr_values *a, const char *name)
{
    int i = attr_index(t, name);
    return i >= 0 && a->v[i] && a->v[i][0] ? a->v[i] : NULL;
}

static char *attr_take(const tag_info *t, attr_values *a, const char *name)
{
    int i = attr_index(t, name);
    char *v = NULL;
    if (i >= 0 && a->v[i] && a->v[i][0]) {
        v = a->v[i];
        a->v[i] = NULL;
    }
    return v;
}

static void attrs_free(attr_values *a)
{
    for (int i = 0; i < MAX_ATTRS; i++) {
        free(a->v[i]);
        a->v[i] = NULL;
    }
}

static const char *type_article(xml_prop_type type)
{
    switch (type) {
    case XML_PROP_FLOAT: return "a float";
    case XML_PROP_INTEGER: return "an integer";
    case XML_PROP_BOOLEAN: return "a boolean";
    case XML_PROP_STRING: return "a string";
    case XML_PROP_RGB: return "an rgb";
    case XML_PROP_SPECTRUM: return "a spectrum";
    case XML_PROP_POINT: return "a point";
    case XML_PROP_VECTOR: return "a vector";
    case XML_PROP_TRANSFORM: return "a transform";
    }
    return "an unknown value";
}

/* "bsdf 'diffuse'", or "scene" for the root. */
static void node_label(const xml_node *n, char *buf, size_t size)
{
    if (n->type)
        snprintf(buf, size, "%s '%.100s'", n->tag, n->type);
    else
        snprintf(buf, size, "%s", n->tag);
}

static void matrix_identity(double m[16])
{
    for (int i = 0; i < 16; i++)
        m[i] = (i % 5 == 0) ? 1.0 : 0.0;
}

/* m = op * m */
static void matrix_premultiply(double m[16], const double op[16])
{
    double r[16];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0;
            for (int k = 0; k < 4; k++)
                s += op[i * 4 + k] * m[k * 4 + j];
            r[i * 4 + j] = s;
        }
    memcpy(m, r, sizeof r);
}

/* ---- files and the search path ----------------------------------------- */

static int path_exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

static int is_folder(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* The first dirs[i]/name that exists (an absolute name: itself, if it
 * exists), caller frees; NULL when there is none (or no memory). This is the
 * one file lookup of the module: includes, spectrum files and
 * xml_resolve_path all go through it. */
static char *resolve_in(char *const *dirs, size_t count, const char *name)
{
    if (name[0] == '/')
        return path_exists(name) ? strdup(name) : NULL;
    for (size_t i = 0; i < count; i++) {
        char *candidate = path_join(dirs[i], name);
        if (!candidate || path_exists(candidate))
            return candidate;
        free(candidate);
    }
    return NULL;
}

static void search_free(search_list *l)
{
    for (size_t i = 0; i < l->count; i++)
        free(l->dirs[i]);
    free(l->dirs);
    l->dirs = NULL;
    l->count = 0;
}

/* *out = dir followed by copies of the folders of from; takes ownership of
 * dir (also on failure). */
static int search_prepend(search_list *out, char *dir, const search_list *from)
{
    search_list made = {calloc(from->count + 1, sizeof *made.dirs), 0};
    if (!made.dirs || !dir) {
        free(made.dirs);
        free(dir);
        return 0;
    }
    made.dirs[made.count++] = dir;
    for (size_t i = 0; i < from->count; i++) {
        if (!(made.dirs[made.count] = strdup(from->dirs[i]))) {
            search_free(&made);
            return 0;
        }
        made.count++;
    }
    *out = made;
    return 1;
}

/* "'a', 'b', 'c'" (cut to fit buf, ending in "..."), for "not found" messages. */
static const char *folder_list(char *const *dirs, size_t count, char *buf, size_t size)
{
    size_t used = 0;
    buf[0] = '\0';
    for (size_t i = 0; i < count && used < size; i++) {
        int n = snprintf(buf + used, size - used, "%s'%s'", i ? ", " : "", dirs[i]);
        used += n > 0 ? (size_t)n : 0;
    }
    if (used >= size && size > 4)
        memcpy(buf + size - 4, "...", 4);
    return buf;
}

/* Keeps a copy of an included file's name for the document's lifetime. */
static const char *store_file_name(parser *p, const char *name)
{
    xml_store *s = p->store;
    char *copy = strdup(name);
    if (!copy || !reserve((void **)&s->files, &s->file_cap, s->file_count + 1, sizeof *s->files)) {
        free(copy);
        return NULL;
    }
    s->files[s->file_count++] = copy;
    return copy;
}

/* ---- $name substitution ------------------------------------------------- */

static define_entry *define_find(parser *p, const char *name)
{
    for (size_t i = 0; i < p->define_count; i++)
        if (strcmp(p->defines[i].name, name) == 0)
            return &p->defines[i];
    return NULL;
}

/* Adds a define; an existing one is replaced only when override is set
 * (a -D given twice: the later wins; a <default> never replaces). */
static pbdr_status define_set(parser *p, const char *name, const char *value, int override)
{
    define_entry *d = define_find(p, name);
    if (d && !override)
        return PBDR_OK;
    char *v = strdup(value);
    if (!v)
        return out_of_memory(p);
    if (d) {
        free(d->value);
        d->value = v;
        d->value_len = strlen(v);
        return PBDR_OK;
    }
    char *n = strdup(name);
    if (!n || !reserve((void **)&p->defines, &p->define_cap, p->define_count + 1, sizeof *p->defines)) {
        free(n);
        free(v);
        return out_of_memory(p);
    }
    p->defines[p->define_count++] = (define_entry){n, v, strlen(n), strlen(v)};
    return PBDR_OK;
}

static pbdr_status append_bytes(parser *p, int line, char **buf, size_t *len, size_t *cap,
                                const char *src, size_t n)
{
    if (n > XML_MAX_VALUE_BYTES - *len)
        return fail_at(p, line, PBDR_ERROR_LIMIT,
                       "attribute value longer than %zu bytes after $ substitution",
                       XML_MAX_VALUE_BYTES);
    if (!reserve((void **)buf, cap, *len + n + 1, 1))
        return out_of_memory(p);
    memcpy(*buf + *len, src, n);
    *len += n;
    (*buf)[*len] = '\0';
    return PBDR_OK;
}

/* Replaces every $name in text (Mitsuba: longest defined name first; a '$'
 * that no define matches is an error). The result is at most
 * XML_MAX_VALUE_BYTES long. */
static pbdr_status substitute(parser *p, int line, const char *text, char **out)
{
    *out = NULL;
    if (!strchr(text, '$')) {
        if (strlen(text) > XML_MAX_VALUE_BYTES)
            return fail_at(p, line, PBDR_ERROR_LIMIT, "attribute value longer than %zu bytes",
                           XML_MAX_VALUE_BYTES);
        *out = strdup(text);
        return *out ? PBDR_OK : out_of_memory(p);
    }
    size_t len = 0, cap = 0;
    char *buf = NULL;
    pbdr_status st = append_bytes(p, line, &buf, &len, &cap, "", 0);
    const char *s = text;
    while (st == PBDR_OK && *s) {
        const char *dollar = strchr(s, '$');
        size_t plain = dollar ? (size_t)(dollar - s) : strlen(s);
        st = append_bytes(p, line, &buf, &len, &cap, s, plain);
        s += plain;
        if (st != PBDR_OK || !dollar)
            break;
        const define_entry *best = NULL;
        for (size_t i = 0; i < p->define_count; i++) {
            const define_entry *d = &p->defines[i];
            if ((!best || d->name_len > best->name_len) && strncmp(s + 1, d->name, d->name_len) == 0)
                best = d;
        }
        if (!best) {
            size_t n = 0;
            while (isalnum((unsigned char)s[1 + n]) || s[1 + n] == '_')
                n++;
            st = n ? fail_at(p, line, PBDR_ERROR_PARSE,
                             "undefined parameter '$%.*s' (give it with a <default> before "
                             "this point or as a define)", (int)(n > 100 ? 100 : n), s + 1)
                   : fail_at(p, line, PBDR_ERROR_PARSE, "'$' not followed by a parameter name");
            break;
        }
        st = append_bytes(p, line, &buf, &len, &cap, best->value, best->value_len);
        s += 1 + best->name_len;
    }
    if (st != PBDR_OK) {
        free(buf);
        return st;
    }
    *out = buf;
    return PBDR_OK;
}

/* ---- ids ---------------------------------------------------------------- */

static size_t hash_string(const char *s)
{
    size_t h = 1469598103934665603u; /* FNV-1a */
    for (; *s; s++)
        h = (h ^ (unsigned char)*s) * 1099511628211u;
    return h;
}

static id_entry *id_find(const parser *p, const char *id)
{
    if (!p->id_cap)
        return NULL;
    for (size_t i = hash_string(id) & (p->id_cap - 1);; i = (i + 1) & (p->id_cap - 1)) {
        if (!p->ids[i].id)
            return NULL;
        if (strcmp(p->ids[i].id, id) == 0)
            return &p->ids[i];
    }
}

static int id_table_grow(parser *p)
{
    size_t cap = p->id_cap ? p->id_cap * 2 : 64;
    id_entry *ids = calloc(cap, sizeof *ids);
    if (!ids)
        return 0;
    for (size_t j = 0; j < p->id_cap; j++) {
        if (!p->ids[j].id)
            continue;
        size_t i = hash_string(p->ids[j].id) & (cap - 1);
        while (ids[i].id)
            i = (i + 1) & (cap - 1);
        ids[i] = p->ids[j];
    }
    free(p->ids);
    p->ids = ids;
    p->id_cap = cap;
    return 1;
}

/* "line 12" within the file being read, "other.xml:12" for another file. */
static const char *position(const parser *p, const char *file, int line, char *buf, size_t size)
{
    if (file == p->file)
        snprintf(buf, size, "line %d", line);
    else
        snprintf(buf, size, "%s:%d", file, line);
    return buf;
}

static pbdr_status id_register(parser *p, const char *id, xml_node *node, int line)
{
    const id_entry *old = id_find(p, id);
    char where[1200];
    if (old)
        return fail_at(p, line, PBDR_ERROR_PARSE, "duplicate id '%.200s' (first defined at %s)", id,
                       position(p, old->file, old->line, where, sizeof where));
    if (2 * (p->id_count + 1) > p->id_cap && !id_table_grow(p))
        return out_of_memory(p);
    char *copy = strdup(id);
    if (!copy)
        return out_of_memory(p);
    size_t i = hash_string(id) & (p->id_cap - 1);
    while (p->ids[i].id)
        i = (i + 1) & (p->id_cap - 1);
    p->ids[i] = (id_entry){copy, node, p->file, line};
    p->id_count++;
    return PBDR_OK;
}

/* ---- nodes -------------------------------------------------------------- */

static xml_node *node_new(parser *p, const char *tag, int line)
{
    xml_store *s = p->store;
    if (!reserve((void **)&s->slots, &s->cap, s->count + 1, sizeof *s->slots))
        return NULL;
    node_slot *slot = calloc(1, sizeof *slot);
    if (!slot)
        return NULL;
    slot->node.tag = strdup(tag);
    if (!slot->node.tag) {
        free(slot);
        return NULL;
    }
    slot->node.file = p->file;
    slot->node.line = line;
    s->slots[s->count++] = slot;
    return &slot->node;
}

static void node_free(xml_node *n)
{
    for (size_t i = 0; i < n->prop_count; i++) {
        free(n->props[i].name);
        free(n->props[i].string);
        spectrum_free(&n->props[i].spectrum);
    }
    for (size_t i = 0; i < n->child_count; i++)
        free(n->children[i].name);
    free(n->props);
    free(n->children);
    free(n->tag);
    free(n->type);
    free(n->id);
    free(n->name);
}

/* Property names and the names of named children share one namespace. */
static pbdr_status check_name_unused(parser *p, const xml_node *owner, const char *name, int line)
{
    int first = 0;
    const char *first_file = owner->file; /* properties come from their owner's file */
    for (size_t i = 0; i < owner->prop_count && !first; i++)
        if (strcmp(owner->props[i].name, name) == 0)
            first = owner->props[i].line;
    for (size_t i = 0; i < owner->child_count && !first; i++)
        if (owner->children[i].name && strcmp(owner->children[i].name, name) == 0) {
            first = owner->children[i].line;
            first_file = owner->children[i].file;
        }
    if (!first)
        return PBDR_OK;
    char label[160], where[1200];
    node_label(owner, label, sizeof label);
    return fail_at(p, line, PBDR_ERROR_PARSE, "duplicate parameter '%.200s' in %s (first given at %s)", name, label,
                   position(p, first_file, first, where, sizeof where));
}

/* ---- scenes older than version 2.0 ------------------------------------- */

/* Mitsuba 3's camel_to_underscore_case: at each lower-case letter followed
 * by an upper-case one, an underscore, and that upper-case letter and the
 * ones right after it in lower case ("toWorld" -> "to_world", "intIOR" ->
 * "int_ior"). Idempotent. Caller frees; NULL when out of memory. */
static char *camel_to_underscore(const char *name)
{
    size_t n = strlen(name);
    char *out = malloc(2 * n + 1), *o = out;
    if (!out)
        return NULL;
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)name[i];
        if (i > 0 && islower((unsigned char)name[i - 1]) && isupper(c)) {
            *o++ = '_';
            *o++ = (char)tolower(c);
            while (i + 1 < n && isupper((unsigned char)name[i + 1]))
                *o++ = (char)tolower((unsigned char)name[++i]);
        } else {
            *o++ = (char)c;
        }
    }
    *o = '\0';
    return out;
}

/* The name of a property or named child in a file older than 2.0, in the
 * underscore case of version 2 (upgrade_from_v1's first step; <default>
 * names and $references are not property names and stay as written). Takes
 * ownership of *name; fails only when out of memory. */
static pbdr_status upgrade_v1_name(parser *p, char **name)
{
    if (!p->upgrade_v1 || !*name)
        return PBDR_OK;
    char *upgraded = camel_to_underscore(*name);
    free(*name);
    *name = upgraded;
    return upgraded ? PBDR_OK : out_of_memory(p);
}

/* Appends a child; takes ownership of name. */
static pbdr_status child_add(parser *p, xml_node *owner, char *name, xml_node *node, int line, int is_ref)
{
    pbdr_status st = name ? check_name_unused(p, owner, name, line) : PBDR_OK;
    if (st == PBDR_OK && !reserve_one_more((void **)&owner->children, owner->child_count,
                                           sizeof *owner->children))
        st = out_of_memory(p);
    if (st != PBDR_OK) {
        free(name);
        return st;
    }
    owner->children[owner->child_count++] = (xml_child){name, node, p->file, line, is_ref};
    return PBDR_OK;
}

/* Appends a property; takes ownership of its strings (also on failure). */
static pbdr_status prop_add(parser *p, xml_node *owner, xml_prop *prop)
{
    pbdr_status st = upgrade_v1_name(p, &prop->name);
    if (st == PBDR_OK)
        st = check_name_unused(p, owner, prop->name, prop->line);
    if (st == PBDR_OK && !reserve_one_more((void **)&owner->props, owner->prop_count, sizeof *owner->props))
        st = out_of_memory(p);
    if (st != PBDR_OK) {
        free(prop->name);
        free(prop->string);
        spectrum_free(&prop->spectrum);
        return st;
    }
    owner->props[owner->prop_count++] = *prop;
    return PBDR_OK;
}

/* ---- attributes and content --------------------------------------------- */

/* Reads an element's attributes into a (substituted), rejecting any the tag
 * does not accept. */
static pbdr_status attrs_read(parser *p, const xmlNode *el, const tag_info *t, attr_values *a)
{
    int line = line_of(el);
    memset(a, 0, sizeof *a);
    for (const xmlAttr *at = el->properties; at; at = at->next) {
        int i = at->ns ? -1 : attr_index(t, (const char *)at->name);
        if (i < 0) {
            char allowed[128] = "";
            for (int k = 0; k < MAX_ATTRS && t->attrs[k]; k++)
                snprintf(allowed + strlen(allowed), sizeof allowed - strlen(allowed), "%s%s",
                         k ? ", " : "", t->attrs[k]);
            attrs_free(a);
            return fail_at(p, line, PBDR_ERROR_PARSE, "unexpected attribute '%s%s%.100s' in <%s> (it takes %s)",
                           at->ns && at->ns->prefix ? (const char *)at->ns->prefix : "",
                           at->ns && at->ns->prefix ? ":" : "", (const char *)at->name, t->name,
                           allowed);
        }
        xmlChar *raw = xmlNodeListGetString(el->doc, at->children, 1);
        pbdr_status st = substitute(p, line, raw ? (const char *)raw : "", &a->v[i]);
        xmlFree(raw);
        if (st != PBDR_OK) {
            attrs_free(a);
            return st;
        }
    }
    /* Mitsuba reserves names and ids that start with '_' for its own use. */
    static const char *const checked[] = {"name", "id", "type"};
    for (size_t k = 0; k < sizeof checked / sizeof checked[0]; k++) {
        int i = attr_index(t, checked[k]);
        if (i < 0 || !a->v[i])
            continue;
        const char *v = a->v[i];
        if (!v[0] || (k < 2 && v[0] == '_')) {
            pbdr_status st = fail_at(p, line, PBDR_ERROR_PARSE,
                                     v[0] ? "invalid %s '%.100s' in <%s>: a leading '_' is reserved"
                                          : "empty %s%.0s in <%s>", checked[k], v, t->name);
            attrs_free(a);
            return st;
        }
    }
    return PBDR_OK;
}

static pbdr_status require_attr(parser *p, const xmlNode *el, const tag_info *t, const attr_values *a,
                                const char *name, const char **out)
{
    *out = attr_get(t, a, name);
    if (*out)
        return PBDR_OK;
    return fail_at(p, line_of(el), PBDR_ERROR_PARSE, "<%s> has no %s attribute", t->name, name);
}

/* Comments and processing instructions are skipped; text must be blank. */
static pbdr_status check_non_element(parser *p, const xmlNode *c, const char *parent)
{
    switch (c->type) {
    case XML_COMMENT_NODE:
    case XML_PI_NODE:
        return PBDR_OK;
    case XML_TEXT_NODE:
        for (const xmlChar *s = c->content; s && *s; s++)
            if (!isspace(*s))
                return fail_at(p, line_of(c), PBDR_ERROR_PARSE, "unexpected text inside <%s>", parent);
        return PBDR_OK;
    case XML_ENTITY_REF_NODE:
        return fail_at(p, line_of(c), PBDR_ERROR_UNSUPPORTED, "entity references are not supported");
    default:
        return fail_at(p, line_of(c), PBDR_ERROR_PARSE, "unexpected content inside <%s>", parent);
    }
}

/* Property elements and transform operations have no element children. */
static pbdr_status check_leaf(parser *p, const xmlNode *el)
{
    for (const xmlNode *c = el->children; c; c = c->next) {
        if (c->type == XML_ELEMENT_NODE)
            return fail_at(p, line_of(c), PBDR_ERROR_PARSE, "<%s> cannot occur inside <%s>",
                           el_name(c), el_name(el));
        pbdr_status st = check_non_element(p, c, el_name(el));
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

/* ---- values ------------------------------------------------------------- */

/* Parses the number list text (separated by commas and/or blanks) into
 * out[0..cap); *count gets the number of entries. */
static pbdr_status parse_numbers(parser *p, int line, const char *what, const char *text,
                                 double *out, size_t cap, size_t *count)
{
    size_t n = 0;
    const char *s = text;
    for (;;) {
        while (*s == ',' || isspace((unsigned char)*s))
            s++;
        if (!*s)
            break;
        const char *end_tok = s;
        while (*end_tok && *end_tok != ',' && !isspace((unsigned char)*end_tok))
            end_tok++;
        if (n == cap)
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: more than %zu numbers in '%.100s'", what, cap, text);
        char *end = NULL;
        double v = strtod_l(s, &end, p->c_locale);
        if (end != end_tok)
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: cannot parse '%.*s' as a number", what,
                           (int)((end_tok - s) > 100 ? 100 : (end_tok - s)), s);
        if (!isfinite(v))
            return fail_at(p, line, PBDR_ERROR_NUMERIC, "%s: '%.*s' is not a finite number", what,
                           (int)((end_tok - s) > 100 ? 100 : (end_tok - s)), s);
        out[n++] = v;
        s = end_tok;
    }
    *count = n;
    return PBDR_OK;
}

/* Exactly one number (surrounding whitespace allowed). */
static pbdr_status parse_number(parser *p, int line, const char *what, const char *text, double *out)
{
    double v[1];
    size_t n = 0;
    if (strchr(text, ','))
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s: cannot parse '%.100s' as a number", what, text);
    pbdr_status st = parse_numbers(p, line, what, text, v, 1, &n);
    if (st == PBDR_OK && n != 1)
        st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: cannot parse '%.100s' as a number", what, text);
    if (st == PBDR_OK)
        *out = v[0];
    return st;
}

/* Integers are stored as doubles (xml_prop.number), so they are limited to
 * the range doubles represent exactly. */
static pbdr_status parse_integer(parser *p, int line, const char *what, const char *text, double *out)
{
    char *end = NULL;
    errno = 0;
    long long v = strtoll(text, &end, 10);
    int ok = end != text;
    for (const char *s = end; ok && *s; s++)
        ok = isspace((unsigned char)*s) != 0;
    if (!ok)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s: cannot parse '%.100s' as an integer", what, text);
    const long long limit = 1LL << 53;
    if (errno == ERANGE || v > limit || v < -limit)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s: integer '%.100s' is out of range (|value| <= 2^53)",
                       what, text);
    *out = (double)v;
    return PBDR_OK;
}

/* A 3-vector from value="a" / value="a, b, c" or x=, y=, z= (missing: def). */
static pbdr_status parse_xyz(parser *p, int line, const char *what, const tag_info *t, const attr_values *a,
                             double def, int need_one, double out[3])
{
    static const char *const axes[3] = {"x", "y", "z"};
    const char *value = attr_get(t, a, "value");
    int have_xyz = 0;
    for (int i = 0; i < 3; i++)
        have_xyz |= attr_get(t, a, axes[i]) != NULL;
    if (value && have_xyz)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s: cannot mix the value and x/y/z attributes", what);
    if (value) {
        size_t n = 0;
        pbdr_status st = parse_numbers(p, line, what, value, out, 3, &n);
        if (st != PBDR_OK)
            return st;
        if (n == 1)
            out[1] = out[2] = out[0];
        else if (n != 3)
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: value must have 1 or 3 numbers, not %zu", what, n);
        return PBDR_OK;
    }
    if (need_one && !have_xyz)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s needs a value or x, y, z attributes", what);
    for (int i = 0; i < 3; i++) {
        const char *s = attr_get(t, a, axes[i]);
        out[i] = def;
        if (s) {
            pbdr_status st = parse_number(p, line, what, s, &out[i]);
            if (st != PBDR_OK)
                return st;
        }
    }
    return PBDR_OK;
}

static pbdr_status parse_triple(parser *p, int line, const char *what, const char *text, double out[3])
{
    size_t n = 0;
    pbdr_status st = parse_numbers(p, line, what, text, out, 3, &n);
    if (st == PBDR_OK && n != 3)
        st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: '%.100s' must have 3 numbers", what, text);
    return st;
}

/* ---- spectra ------------------------------------------------------------ */

/* What Mitsuba requires of a sampled spectrum (two samples or more, strictly
 * increasing wavelengths), and what light and reflectance need (positive
 * wavelengths, no negative value: Mitsuba's spectral variants refuse those
 * too). */
static pbdr_status spectrum_check(parser *p, int line, const char *what, const spectrum *s)
{
    if (s->count < 2)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s: a spectrum needs at least two wavelength:value pairs", what);
    for (size_t i = 0; i < s->count; i++) {
        double w = s->wavelengths[i], v = s->values[i];
        if (!(w > 0))
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: wavelength %g nm is not positive", what, w);
        if (i > 0 && !(w > s->wavelengths[i - 1]))
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: wavelengths must increase, but %g nm follows %g nm", what,
                           w, s->wavelengths[i - 1]);
        if (v < 0)
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: the value at %g nm is negative (%g)", what, w, v);
    }
    return PBDR_OK;
}

static int spectrum_push(spectrum *s, size_t *cap, double wavelength, double value)
{
    if (s->count == *cap) {
        size_t n = *cap ? 2 * *cap : 16;
        double *w = realloc(s->wavelengths, n * sizeof *w);
        if (w)
            s->wavelengths = w;
        double *v = w ? realloc(s->values, n * sizeof *v) : NULL;
        if (!v)
            return 0;
        s->values = v;
        *cap = n;
    }
    s->wavelengths[s->count] = wavelength;
    s->values[s->count++] = value;
    return 1;
}

/* Mitsuba's two inline forms: value="v" (uniform) or value="wavelength:value,
 * ..." (piecewise linear; the pairs are separated by commas and/or blanks). */
static pbdr_status parse_spectrum_value(parser *p, int line, const char *what, const char *text, spectrum *out)
{
    if (!strchr(text, ':')) {
        out->kind = SPECTRUM_UNIFORM;
        pbdr_status st = parse_number(p, line, what, text, &out->value);
        if (st == PBDR_OK && out->value < 0)
            st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: the value %g is negative", what, out->value);
        return st;
    }
    out->kind = SPECTRUM_SAMPLED;
    size_t cap = 0;
    for (const char *s = text;;) {
        while (*s == ',' || isspace((unsigned char)*s))
            s++;
        if (!*s)
            break;
        const char *end = s;
        while (*end && *end != ',' && !isspace((unsigned char)*end))
            end++;
        int len = (int)((end - s) > 100 ? 100 : (end - s));
        const char *colon = memchr(s, ':', (size_t)(end - s));
        char *w_end = NULL, *v_end = NULL;
        double w = colon ? strtod_l(s, &w_end, p->c_locale) : 0;
        double v = colon && w_end == colon ? strtod_l(colon + 1, &v_end, p->c_locale) : 0;
        if (!colon || w_end != colon || colon + 1 == end || v_end != end)
            return fail_at(p, line, PBDR_ERROR_PARSE, "%s: '%.*s' is not a wavelength:value pair", what, len, s);
        if (!isfinite(w) || !isfinite(v))
            return fail_at(p, line, PBDR_ERROR_NUMERIC, "%s: '%.*s' is not finite", what, len, s);
        if (!spectrum_push(out, &cap, w, v))
            return out_of_memory(p);
        s = end;
    }
    return spectrum_check(p, line, what, out);
}

/* "'a', 'b'" for the folders a "not found" message lists: first (when not
 * NULL), then those of l, each folder once. */
static const char *looked_in(const char *first, const search_list *l, char *buf, size_t size)
{
    char *unique[XML_MAX_INCLUDE_DEPTH + 64];
    size_t n = 0, cap = sizeof unique / sizeof unique[0];
    for (size_t i = first ? 0 : 1; i <= l->count && n < cap; i++) {
        char *dir = i == 0 ? (char *)first : l->dirs[i - 1];
        size_t k = 0;
        while (k < n && strcmp(unique[k], dir) != 0)
            k++;
        if (k == n)
            unique[n++] = dir;
    }
    return folder_list(unique, n, buf, size);
}

/* Reads a file the document names (an include, a spectrum file), counting it
 * against the document's XML_MAX_FILE_BYTES. */
static pbdr_status read_named_file(parser *p, int line, const char *what, const char *path, char **text, size_t *size)
{
    /* checked before opening: opening a FIFO or a device could block */
    struct stat info;
    if (stat(path, &info) == 0 && !S_ISREG(info.st_mode))
        return fail_at(p, line, PBDR_ERROR_IO, "%s: %s: not a regular file", what, path);
    pbdr_status st = file_read_all(p->ctx, path, XML_MAX_FILE_BYTES - p->bytes_read, text, size);
    if (st == PBDR_ERROR_LIMIT)
        return fail_at(p, line, st, "%s: with '%s' the scene and the files it reads are more than %zu bytes", what,
                       path, XML_MAX_FILE_BYTES);
    if (st != PBDR_OK) {
        pbdr_error_prefix(p->ctx, "%s:%d: %s", p->file, line, what);
        return st;
    }
    p->bytes_read += *size;
    return PBDR_OK;
}

/* <spectrum filename="x.spd">: one "wavelength value" pair a line; blank
 * lines and '#' comments are skipped (Mitsuba's .spd files). The name is
 * looked up along the search path at this point, as Mitsuba does. */
static pbdr_status read_spectrum_file(parser *p, int line, const char *what, const char *name, spectrum *out)
{
    char folders[600];
    char *path = resolve_in(p->search.dirs, p->search.count, name);
    if (!path)
        return fail_at(p, line, PBDR_ERROR_IO, "%s: spectrum file '%s' not found (looked in %s)", what, name,
                       looked_in(NULL, &p->search, folders, sizeof folders));
    char *text = NULL;
    size_t size = 0, cap = 0;
    pbdr_status st = read_named_file(p, line, what, path, &text, &size);
    out->kind = SPECTRUM_SAMPLED;
    int file_line = 1;
    for (const char *s = text; st == PBDR_OK && s && *s; file_line++) {
        const char *eol = strchr(s, '\n');
        const char *end = eol ? eol : s + strlen(s), *q = s;
        double pair[2];
        int n = 0, bad = 0;
        while (!bad) {
            while (q < end && (*q == ' ' || *q == '\t' || *q == '\r' || *q == ','))
                q++;
            if (q == end || *q == '#')
                break;
            char *num_end = NULL;
            double v = strtod_l(q, &num_end, p->c_locale);
            bad = num_end == q || n == 2 || !isfinite(v) ||
                  (num_end < end && !isspace((unsigned char)*num_end) && *num_end != ',' && *num_end != '#');
            if (!bad)
                pair[n++] = v;
            q = num_end;
        }
        if (bad || n == 1) {
            int len = (int)((end - s) > 100 ? 100 : (end - s));
            st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: %s:%d: expected a wavelength and a value, not '%.*s'", what,
                         path, file_line, len, s);
        } else if (n == 2 && !spectrum_push(out, &cap, pair[0], pair[1])) {
            st = out_of_memory(p);
        }
        s = eol ? eol + 1 : NULL;
    }
    if (st == PBDR_OK) {
        char file_what[1200];
        snprintf(file_what, sizeof file_what, "%s: %s", what, path);
        st = spectrum_check(p, line, file_what, out);
    }
    free(text);
    free(path);
    return st;
}

static pbdr_status parse_spectrum_attrs(parser *p, int line, const char *what, const tag_info *t,
                                        const attr_values *a, spectrum *out)
{
    const char *value = attr_get(t, a, "value"), *filename = attr_get(t, a, "filename");
    if (!value == !filename)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s needs exactly one of the value and filename attributes", what);
    return value ? parse_spectrum_value(p, line, what, value, out) : read_spectrum_file(p, line, what, filename, out);
}

static void cross3(const double a[3], const double b[3], double out[3])
{
    double r[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    memcpy(out, r, sizeof r);
}

static double norm3(const double a[3])
{
    return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
}

/* <lookat>: Mitsuba's Transform4f::look_at; the matrix columns are (left,
 * up, dir, origin). When up is missing, zero or parallel to the view
 * direction, the first tangent of Mitsuba's coordinate_system(dir) (Duff et
 * al. 2017) is used. */
static pbdr_status lookat_matrix(parser *p, int line, const double origin[3], const double target[3],
                                 const double *up_given, double m[16])
{
    double dir[3] = {target[0] - origin[0], target[1] - origin[1], target[2] - origin[2]};
    double len = norm3(dir);
    if (!(len > 0) || !isfinite(len))
        return fail_at(p, line, PBDR_ERROR_PARSE, "<lookat>: origin and target must differ");
    for (int i = 0; i < 3; i++)
        dir[i] /= len;
    double up[3] = {0, 0, 0}, left[3];
    if (up_given)
        memcpy(up, up_given, sizeof up);
    cross3(up, dir, left);
    if (!(norm3(left) > 1e-12 * norm3(up))) {
        double sign = copysign(1.0, dir[2]);
        double ia = -1.0 / (sign + dir[2]);
        double b = dir[0] * dir[1] * ia;
        up[0] = 1.0 + sign * dir[0] * dir[0] * ia;
        up[1] = sign * b;
        up[2] = -sign * dir[0];
        cross3(up, dir, left);
    }
    double l = norm3(left);
    for (int i = 0; i < 3; i++)
        left[i] /= l;
    double new_up[3];
    cross3(dir, left, new_up);
    const double *cols[4] = {left, new_up, dir, origin};
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 4; c++)
            m[r * 4 + c] = cols[c][r];
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
    for (int i = 0; i < 16; i++)
        if (!isfinite(m[i]))
            return fail_at(p, line, PBDR_ERROR_NUMERIC, "<lookat>: the transformation is not finite");
    return PBDR_OK;
}

/* Rodrigues' rotation about a (normalised) axis, right-handed, in degrees. */
static void rotation_matrix(const double axis[3], double degrees, double m[16])
{
    double n = norm3(axis), x = axis[0] / n, y = axis[1] / n, z = axis[2] / n;
    double rad = degrees * (M_PI / 180.0), s = sin(rad), c = cos(rad), k = 1.0 - c;
    double r[16] = {
        c + x * x * k,     x * y * k - z * s, x * z * k + y * s, 0,
        y * x * k + z * s, c + y * y * k,     y * z * k - x * s, 0,
        z * x * k - y * s, z * y * k + x * s, c + z * z * k,     0,
        0,                 0,                 0,                 1,
    };
    memcpy(m, r, sizeof r);
}

static pbdr_status transform_op_matrix(parser *p, const xmlNode *el, const tag_info *t, const attr_values *a,
                                       double m[16])
{
    int line = line_of(el);
    char what[32];
    snprintf(what, sizeof what, "<%s>", t->name);
    matrix_identity(m);
    pbdr_status st = PBDR_OK;
    double v[16];
    switch ((transform_op)t->sub) {
    case OP_TRANSLATE:
        st = parse_xyz(p, line, what, t, a, 0.0, 1, v);
        m[3] = v[0], m[7] = v[1], m[11] = v[2];
        break;
    case OP_SCALE:
        st = parse_xyz(p, line, what, t, a, 1.0, 1, v);
        m[0] = v[0], m[5] = v[1], m[10] = v[2];
        break;
    case OP_ROTATE: {
        const char *angle_text = NULL;
        double angle = 0;
        st = parse_xyz(p, line, what, t, a, 0.0, 0, v);
        if (st == PBDR_OK)
            st = require_attr(p, el, t, a, "angle", &angle_text);
        if (st == PBDR_OK)
            st = parse_number(p, line, what, angle_text, &angle);
        if (st == PBDR_OK && !(norm3(v) > 0))
            st = fail_at(p, line, PBDR_ERROR_PARSE, "<rotate>: the axis (x, y, z) must not be zero");
        if (st == PBDR_OK)
            rotation_matrix(v, angle, m);
        break;
    }
    case OP_MATRIX: {
        const char *text = NULL;
        size_t n = 0;
        st = require_attr(p, el, t, a, "value", &text);
        if (st == PBDR_OK)
            st = parse_numbers(p, line, what, text, v, 16, &n);
        if (st == PBDR_OK && n == 16)
            memcpy(m, v, sizeof v);
        else if (st == PBDR_OK && n == 9)
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++)
                    m[r * 4 + c] = v[r * 3 + c];
        else if (st == PBDR_OK)
            st = fail_at(p, line, PBDR_ERROR_PARSE, "<matrix>: value must have 16 or 9 numbers, not %zu", n);
        break;
    }
    case OP_LOOKAT: {
        const char *o_text = NULL, *t_text = NULL, *u_text = attr_get(t, a, "up");
        double origin[3], target[3], up[3];
        st = require_attr(p, el, t, a, "origin", &o_text);
        if (st == PBDR_OK)
            st = require_attr(p, el, t, a, "target", &t_text);
        if (st == PBDR_OK)
            st = parse_triple(p, line, "<lookat> origin", o_text, origin);
        if (st == PBDR_OK)
            st = parse_triple(p, line, "<lookat> target", t_text, target);
        if (st == PBDR_OK && u_text)
            st = parse_triple(p, line, "<lookat> up", u_text, up);
        if (st == PBDR_OK)
            st = lookat_matrix(p, line, origin, target, u_text ? up : NULL, m);
        break;
    }
    }
    return st;
}

/* The operations inside a <transform>, each applied after the ones before. */
static pbdr_status parse_transform_ops(parser *p, const xmlNode *el, int depth, double m[16])
{
    matrix_identity(m);
    for (const xmlNode *c = el->children; c; c = c->next) {
        pbdr_status st;
        if (c->type != XML_ELEMENT_NODE) {
            st = check_non_element(p, c, "transform");
            if (st != PBDR_OK)
                return st;
            continue;
        }
        /* Mitsuba 3 before 3.6 also renamed the <lookAt> of files older than 2.0 */
        const char *op_name = p->upgrade_v1 && strcmp(el_name(c), "lookAt") == 0 ? "lookat" : el_name(c);
        const tag_info *t = c->ns ? NULL : find_tag(op_name);
        if (!t || t->kind != TAG_TRANSFORM_OP)
            return fail_at(p, line_of(c), PBDR_ERROR_PARSE,
                           "<transform> can only contain translate, rotate, scale, matrix and "
                           "lookat, not <%s>", el_name(c));
        if (depth + 1 > XML_MAX_DEPTH)
            return fail_at(p, line_of(c), PBDR_ERROR_LIMIT, "elements nested deeper than %d levels",
                           XML_MAX_DEPTH);
        attr_values a;
        double op[16];
        st = attrs_read(p, c, t, &a);
        if (st != PBDR_OK)
            return st;
        st = transform_op_matrix(p, c, t, &a, op);
        attrs_free(&a);
        if (st == PBDR_OK)
            st = check_leaf(p, c);
        if (st != PBDR_OK)
            return st;
        matrix_premultiply(m, op);
    }
    return PBDR_OK;
}

/* ---- elements ----------------------------------------------------------- */

static pbdr_status parse_element(parser *p, const xmlNode *el, xml_node *owner, int depth);
static pbdr_status parse_version(parser *p, int line, const char *text, int version[3]);

/* The rest of Mitsuba's upgrade_from_v1, once an object of a file older than
 * 2.0 holds all its (already renamed) properties: a `diffuse` BSDF's
 * diffuse_reflectance is its reflectance, and uoffset, voffset, uscale and
 * vscale (defaults 0, 0, 1, 1) become the transform to_uv =
 * scale(uscale, vscale, 1) * translate(uoffset, voffset, 0). */
static pbdr_status upgrade_v1_node(parser *p, xml_node *n)
{
    pbdr_status st = PBDR_OK;
    if (n->type && strcmp(n->type, "diffuse") == 0) {
        char **name = NULL;
        int line = 0;
        for (size_t i = 0; i < n->prop_count && !name; i++)
            if (strcmp(n->props[i].name, "diffuse_reflectance") == 0)
                name = &n->props[i].name, line = n->props[i].line;
        for (size_t i = 0; i < n->child_count && !name; i++)
            if (n->children[i].name && strcmp(n->children[i].name, "diffuse_reflectance") == 0)
                name = &n->children[i].name, line = n->children[i].line;
        if (name && (st = check_name_unused(p, n, "reflectance", line)) == PBDR_OK) {
            char *renamed = strdup("reflectance");
            if (!renamed)
                return out_of_memory(p);
            free(*name);
            *name = renamed;
        }
    }
    if (st != PBDR_OK)
        return st;
    static const char *const uv_names[4] = {"uoffset", "voffset", "uscale", "vscale"};
    double uv[4] = {0.0, 0.0, 1.0, 1.0};
    int line = 0;
    for (size_t i = 0; i < n->prop_count; i++)
        for (int k = 0; k < 4; k++) {
            const xml_prop *pr = &n->props[i];
            if (strcmp(pr->name, uv_names[k]) != 0)
                continue;
            if (pr->type != XML_PROP_FLOAT && pr->type != XML_PROP_INTEGER)
                return fail_at(p, pr->line, PBDR_ERROR_PARSE,
                               "'%s' must be a number (a version 1 texture offset or scale)", pr->name);
            uv[k] = pr->number;
            line = line ? line : pr->line;
        }
    if (!line)
        return PBDR_OK;
    size_t kept = 0;
    for (size_t i = 0; i < n->prop_count; i++) {
        xml_prop *pr = &n->props[i];
        int k = 0;
        while (k < 4 && strcmp(pr->name, uv_names[k]) != 0)
            k++;
        if (k < 4) {
            free(pr->name);
            free(pr->string);
            spectrum_free(&pr->spectrum);
        } else {
            n->props[kept++] = *pr;
        }
    }
    n->prop_count = kept;
    xml_prop to_uv = {.type = XML_PROP_TRANSFORM, .line = line};
    if (!(to_uv.name = strdup("to_uv")))
        return out_of_memory(p);
    matrix_identity(to_uv.matrix);
    to_uv.matrix[0] = uv[2];
    to_uv.matrix[3] = uv[2] * uv[0];
    to_uv.matrix[5] = uv[3];
    to_uv.matrix[7] = uv[3] * uv[1];
    return prop_add(p, n, &to_uv);
}

static pbdr_status parse_object_body(parser *p, const xmlNode *el, xml_node *node, int depth)
{
    for (const xmlNode *c = el->children; c; c = c->next) {
        pbdr_status st = c->type == XML_ELEMENT_NODE ? parse_element(p, c, node, depth + 1)
                                                     : check_non_element(p, c, el_name(el));
        if (st != PBDR_OK)
            return st;
    }
    return PBDR_OK;
}

/* An object element; the root element of an included file (file_root) also
 * has a version, and the include may give its name. */
static pbdr_status parse_object(parser *p, const xmlNode *el, const tag_info *t, xml_node *owner, int depth,
                                const char *name_override, int file_root)
{
    int line = line_of(el);
    attr_values a;
    const char *type, *version;
    tag_info root_tag = *t;
    if (file_root) {
        int free_slot = 0;
        while (root_tag.attrs[free_slot])
            free_slot++;
        root_tag.attrs[free_slot] = "version";
        t = &root_tag;
    }
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "type", &type);
    if (st == PBDR_OK && file_root) {
        int v[3];
        st = require_attr(p, el, t, &a, "version", &version);
        if (st == PBDR_OK)
            st = parse_version(p, line, version, v);
        p->upgrade_v1 = st == PBDR_OK && v[0] < 2;
    }
    xml_node *node = NULL;
    if (st == PBDR_OK && !(node = node_new(p, t->name, line)))
        st = out_of_memory(p);
    if (st == PBDR_OK) {
        node->type = attr_take(t, &a, "type");
        node->id = attr_take(t, &a, "id");
        if (node->id)
            st = id_register(p, node->id, node, line);
    }
    if (st == PBDR_OK) {
        /* an include's name belongs to the including file (upgraded there) */
        char *child_name = name_override ? strdup(name_override) : attr_take(t, &a, "name");
        if (name_override && !child_name)
            st = out_of_memory(p);
        else if (!name_override)
            st = upgrade_v1_name(p, &child_name);
        node->name = child_name ? strdup(child_name) : NULL;
        if (st != PBDR_OK || (child_name && !node->name)) {
            free(child_name);
            st = out_of_memory(p);
        } else {
            st = child_add(p, owner, child_name, node, line, 0);
        }
    }
    attrs_free(&a);
    if (st == PBDR_OK)
        st = parse_object_body(p, el, node, depth);
    if (st == PBDR_OK && p->upgrade_v1)
        st = upgrade_v1_node(p, node);
    return st;
}

/* Properties belong to objects: one directly inside a <scene> (of the scene
 * file or of an included file) is an error. */
static pbdr_status check_not_scene_level(parser *p, const xmlNode *el, int line, const char *what)
{
    if (p->scene && el->parent == p->scene)
        return fail_at(p, line, PBDR_ERROR_PARSE, "%s cannot occur directly inside <scene>: parameters belong to an "
                       "object", what);
    return PBDR_OK;
}

/* <spectrum type="blackbody" name=...> with the float parameters of Mitsuba's
 * blackbody plugin: temperature (required), wavelength_min, wavelength_max.
 * Its parameters are read with an xml_query over a node of their own, so
 * they are checked like any plugin's. */
static pbdr_status parse_spectrum_plugin(parser *p, const xmlNode *el, xml_node *owner, int depth)
{
    static const tag_info plugin_tag = {"spectrum", TAG_PROPERTY, XML_PROP_SPECTRUM, {"type", "name"}};
    int line = line_of(el);
    attr_values a;
    const char *type = NULL, *name = NULL;
    char what[160];
    pbdr_status st = attrs_read(p, el, &plugin_tag, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, &plugin_tag, &a, "type", &type);
    if (st == PBDR_OK)
        st = require_attr(p, el, &plugin_tag, &a, "name", &name);
    if (st == PBDR_OK) {
        snprintf(what, sizeof what, "<spectrum type='%.40s' name='%.100s'>", type, name);
        st = check_not_scene_level(p, el, line, what);
    }
    if (st == PBDR_OK && strcmp(type, "blackbody") != 0)
        st = fail_at(p, line, PBDR_ERROR_UNSUPPORTED, "%s: the only spectrum plugin pbdr reads is 'blackbody' (give "
                     "other spectra as value='wavelength:value, ...')", what);
    xml_node params = {.file = p->file, .line = line};
    if (st == PBDR_OK && (!(params.tag = strdup("spectrum")) || !(params.type = strdup(type))))
        st = out_of_memory(p);
    if (st == PBDR_OK)
        st = parse_object_body(p, el, &params, depth);
    if (st == PBDR_OK && params.child_count)
        st = fail_at(p, params.children[0].line, PBDR_ERROR_PARSE, "%s takes no nested objects", what);
    xml_prop prop = {.type = XML_PROP_SPECTRUM, .line = line};
    if (st == PBDR_OK) {
        xml_query q = xml_query_begin(p->ctx, p->doc, &params);
        int given = xml_has(&q, "temperature");
        double temperature = xml_float(&q, "temperature", 0);
        double lo = xml_float(&q, "wavelength_min", SPECTRUM_LAMBDA_MIN);
        double hi = xml_float(&q, "wavelength_max", SPECTRUM_LAMBDA_MAX);
        if (q.status == PBDR_OK && !given)
            xml_query_fail(&q, PBDR_ERROR_PARSE, "the parameter 'temperature' is required");
        else if (q.status == PBDR_OK && !(temperature > 0))
            xml_query_fail(&q, PBDR_ERROR_PARSE, "'temperature' must be positive (kelvin), not %g", temperature);
        else if (q.status == PBDR_OK && !(lo > 0 && lo < hi))
            xml_query_fail(&q, PBDR_ERROR_PARSE, "needs 0 < wavelength_min < wavelength_max, not %g and %g", lo, hi);
        st = xml_query_end(&q);
        prop.spectrum = (spectrum){.kind = SPECTRUM_BLACKBODY, .temperature = temperature, .range = {lo, hi}};
    }
    if (st == PBDR_OK) {
        prop.name = attr_take(&plugin_tag, &a, "name");
        st = prop_add(p, owner, &prop);
    }
    node_free(&params);
    attrs_free(&a);
    return st;
}

static pbdr_status parse_property(parser *p, const xmlNode *el, const tag_info *t, xml_node *owner, int depth)
{
    int line = line_of(el);
    if (t->sub == XML_PROP_SPECTRUM && xmlHasProp(el, (const xmlChar *)"type"))
        return parse_spectrum_plugin(p, el, owner, depth);
    attr_values a;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    xml_prop prop = {0};
    prop.type = (xml_prop_type)t->sub;
    prop.line = line;
    const char *name = NULL, *value = NULL;
    char what[160];
    st = require_attr(p, el, t, &a, "name", &name);
    if (st == PBDR_OK) {
        snprintf(what, sizeof what, "<%s name='%.100s'>", t->name, name);
        st = check_not_scene_level(p, el, line, what);
    }
    if (st == PBDR_OK) {
        if (t->sub != XML_PROP_POINT && t->sub != XML_PROP_VECTOR && t->sub != XML_PROP_TRANSFORM &&
            t->sub != XML_PROP_SPECTRUM && t->sub != XML_PROP_STRING)
            st = require_attr(p, el, t, &a, "value", &value);
    }
    size_t n = 0;
    if (st == PBDR_OK) {
        switch (prop.type) {
        case XML_PROP_FLOAT:
            st = parse_number(p, line, what, value, &prop.number);
            break;
        case XML_PROP_INTEGER:
            st = parse_integer(p, line, what, value, &prop.number);
            break;
        case XML_PROP_BOOLEAN:
            if (strcasecmp(value, "true") == 0)
                prop.number = 1;
            else if (strcasecmp(value, "false") == 0)
                prop.number = 0;
            else
                st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: '%.100s' is not a boolean (true or false)",
                             what, value);
            break;
        case XML_PROP_STRING: {
            /* an empty string is a valid value, so read it directly */
            int i = attr_index(t, "value");
            if (!a.v[i])
                st = fail_at(p, line, PBDR_ERROR_PARSE, "<string> has no value attribute");
            else {
                prop.string = a.v[i];
                a.v[i] = NULL;
            }
            break;
        }
        case XML_PROP_RGB:
            st = parse_numbers(p, line, what, value, prop.vec, 3, &n);
            if (st == PBDR_OK && n == 1)
                prop.vec[1] = prop.vec[2] = prop.vec[0];
            else if (st == PBDR_OK && n != 3)
                st = fail_at(p, line, PBDR_ERROR_PARSE, "%s: value must have 1 or 3 numbers, not %zu", what, n);
            break;
        case XML_PROP_SPECTRUM:
            st = parse_spectrum_attrs(p, line, what, t, &a, &prop.spectrum);
            break;
        case XML_PROP_POINT:
        case XML_PROP_VECTOR:
            st = parse_xyz(p, line, what, t, &a, 0.0, 0, prop.vec);
            break;
        case XML_PROP_TRANSFORM:
            st = parse_transform_ops(p, el, depth, prop.matrix);
            break;
        }
    }
    if (st == PBDR_OK && prop.type != XML_PROP_TRANSFORM)
        st = check_leaf(p, el);
    if (st == PBDR_OK) {
        prop.name = attr_take(t, &a, "name");
        st = prop_add(p, owner, &prop);
    } else {
        free(prop.string);
        spectrum_free(&prop.spectrum);
    }
    attrs_free(&a);
    return st;
}

static pbdr_status parse_ref(parser *p, const xmlNode *el, const tag_info *t, xml_node *owner)
{
    int line = line_of(el);
    attr_values a;
    const char *id;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "id", &id);
    if (st == PBDR_OK)
        st = check_leaf(p, el);
    if (st == PBDR_OK && !reserve((void **)&p->refs, &p->ref_cap, p->ref_count + 1, sizeof *p->refs))
        st = out_of_memory(p);
    if (st == PBDR_OK) {
        size_t index = owner->child_count;
        char *name = attr_take(t, &a, "name");
        st = upgrade_v1_name(p, &name);
        if (st == PBDR_OK)
            st = child_add(p, owner, name, NULL, line, 1);
        if (st == PBDR_OK)
            p->refs[p->ref_count++] = (pending_ref){owner, index, attr_take(t, &a, "id"), p->file, line};
    }
    attrs_free(&a);
    return st;
}

static pbdr_status parse_default(parser *p, const xmlNode *el, const tag_info *t)
{
    attr_values a;
    const char *name, *value = NULL;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "name", &name);
    if (st == PBDR_OK) {
        int i = attr_index(t, "value");
        value = a.v[i];
        if (!value)
            st = fail_at(p, line_of(el), PBDR_ERROR_PARSE, "<default> has no value attribute");
    }
    if (st == PBDR_OK)
        st = check_leaf(p, el);
    if (st == PBDR_OK)
        st = define_set(p, name, value, 0);
    attrs_free(&a);
    return st;
}

static pbdr_status parse_alias(parser *p, const xmlNode *el, const tag_info *t)
{
    int line = line_of(el);
    attr_values a;
    const char *id, *as;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "id", &id);
    if (st == PBDR_OK)
        st = require_attr(p, el, t, &a, "as", &as);
    if (st == PBDR_OK)
        st = check_leaf(p, el);
    if (st == PBDR_OK) {
        const id_entry *target = id_find(p, id);
        if (!target)
            st = fail_at(p, line, PBDR_ERROR_PARSE,
                         "<alias>: no object with id '%.200s' is defined before this point", id);
        else
            st = id_register(p, as, target->node, line);
    }
    attrs_free(&a);
    return st;
}

/* <path value>: a folder looked up next to this file, then along the search
 * path; it goes to the front of the search path (Mitsuba's FileResolver
 * prepend). Only directly inside a <scene>. */
static pbdr_status parse_path(parser *p, const xmlNode *el, const tag_info *t)
{
    int line = line_of(el);
    attr_values a;
    const char *value = NULL;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "value", &value);
    if (st == PBDR_OK)
        st = check_leaf(p, el);
    if (st == PBDR_OK && !(p->scene && el->parent == p->scene))
        st = fail_at(p, line, PBDR_ERROR_PARSE, "<path> can only occur directly inside <scene>");
    char *dir = NULL, folders[600];
    if (st == PBDR_OK) {
        if (value[0] == '/') {
            dir = strdup(value);
        } else {
            dir = path_join(p->dir, value);
            if (dir && !path_exists(dir)) {
                free(dir);
                dir = resolve_in(p->search.dirs, p->search.count, value);
            }
        }
        if (!dir || !path_exists(dir))
            st = value[0] == '/' ? fail_at(p, line, PBDR_ERROR_IO, "<path>: folder '%s' not found", value)
                                 : fail_at(p, line, PBDR_ERROR_IO, "<path>: folder '%s' not found (looked in %s)",
                                           value, looked_in(p->dir, &p->search, folders, sizeof folders));
        else if (!is_folder(dir))
            st = fail_at(p, line, PBDR_ERROR_IO, "<path>: '%s' is not a folder", dir);
    }
    search_list grown;
    if (st == PBDR_OK) {
        if (search_prepend(&grown, dir, &p->search)) {
            search_free(&p->search);
            p->search = grown;
        } else {
            st = out_of_memory(p);
        }
        dir = NULL;
    }
    free(dir);
    attrs_free(&a);
    return st;
}

/* An include that reaches a file being read makes a cycle: "'a.xml' ->
 * 'b.xml' -> 'a.xml'" names every file of it. */
static pbdr_status check_include_cycle(parser *p, int line, const char *path, const char *real)
{
    for (int i = 0; i < p->open_count; i++) {
        if (strcmp(p->open[i].real, real) != 0)
            continue;
        char chain[1500] = "";
        for (int k = i; k < p->open_count; k++) {
            size_t used = strlen(chain);
            snprintf(chain + used, sizeof chain - used, "'%s' -> ", p->open[k].name);
        }
        size_t used = strlen(chain);
        snprintf(chain + used, sizeof chain - used, "'%s'", path);
        return fail_at(p, line, PBDR_ERROR_PARSE, "<include>: include cycle: %s", chain);
    }
    return PBDR_OK;
}

static pbdr_status read_tree(parser *p, const char *text, size_t size, xmlDocPtr *out);

/* The root element of an included file: a <scene>, whose elements are read
 * as if they stood in place of the <include> (same owner, same depth), or one
 * object, which becomes a child of the owner. */
static pbdr_status parse_included_root(parser *p, const xmlNode *root, xml_node *owner, const char *name,
                                       const char *include_file, int include_line, int depth)
{
    int line = line_of(root);
    const tag_info *t = root->ns ? NULL : find_tag(el_name(root));
    if (t && t->kind == TAG_OBJECT)
        return parse_object(p, root, t, owner, depth, name, 1);
    if (!t || t->kind != TAG_SCENE)
        return fail_at(p, line, PBDR_ERROR_PARSE, "the root element of an included file must be <scene> or an "
                       "object (<shape>, <bsdf>, ...), not <%.100s>", el_name(root));
    if (name)
        return pbdr_fail(p->ctx, PBDR_ERROR_PARSE, "%s:%d: <include name='%.100s'>: the included file is a <scene>, "
                         "whose objects keep their own names", include_file, include_line, name);
    /* Mitsuba 3 before its 3.6 parser read an included <scene> without a
     * version, so it is optional here; when given it must be valid. */
    attr_values a;
    pbdr_status st = attrs_read(p, root, t, &a);
    const char *version = st == PBDR_OK ? attr_get(t, &a, "version") : NULL;
    int v[3];
    if (version)
        st = parse_version(p, line, version, v);
    attrs_free(&a);
    if (st != PBDR_OK)
        return st;
    /* without a version: not upgraded (Mitsuba 3 before 3.6 upgraded by the version attribute only) */
    p->upgrade_v1 = version && v[0] < 2;
    p->scene = root;
    return parse_object_body(p, root, owner, depth - 1);
}

/* <include filename [name]>: the file is looked up with the including file's
 * folder in front of the search path and read with that search path; its
 * <path>s count until it ends. */
static pbdr_status parse_include(parser *p, const xmlNode *el, const tag_info *t, xml_node *owner, int depth)
{
    int line = line_of(el);
    attr_values a;
    const char *filename = NULL;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "filename", &filename);
    if (st == PBDR_OK)
        st = check_leaf(p, el);
    if (st == PBDR_OK && p->include_count == XML_MAX_INCLUDES)
        st = fail_at(p, line, PBDR_ERROR_LIMIT, "<include>: more than %d includes in one scene", XML_MAX_INCLUDES);
    if (st == PBDR_OK && p->include_depth == XML_MAX_INCLUDE_DEPTH)
        st = fail_at(p, line, PBDR_ERROR_LIMIT, "<include>: includes nested more than %d files deep",
                     XML_MAX_INCLUDE_DEPTH);
    search_list inc = {0};
    char *path = NULL, *real = NULL, *text = NULL, *dir = NULL, folders[600];
    size_t size = 0;
    if (st == PBDR_OK && !search_prepend(&inc, strdup(p->dir), &p->search))
        st = out_of_memory(p);
    if (st == PBDR_OK && !(path = resolve_in(inc.dirs, inc.count, filename)))
        st = fail_at(p, line, PBDR_ERROR_IO, "<include>: file '%s' not found (looked in %s)", filename,
                     looked_in(NULL, &inc, folders, sizeof folders));
    if (st == PBDR_OK && !(real = realpath(path, NULL)))
        st = fail_at(p, line, PBDR_ERROR_IO, "<include>: %s: %s", path, strerror(errno));
    if (st == PBDR_OK)
        st = check_include_cycle(p, line, path, real);
    if (st == PBDR_OK)
        st = read_named_file(p, line, "<include>", path, &text, &size);
    const char *stored = NULL;
    if (st == PBDR_OK && (!(stored = store_file_name(p, path)) || !(dir = path_dirname(path))))
        st = out_of_memory(p);
    if (st == PBDR_OK) {
        const char *file = p->file, *file_dir = p->dir;
        const xmlNode *scene = p->scene;
        int upgrade_v1 = p->upgrade_v1;
        search_list search = p->search;
        p->file = stored;
        p->dir = dir;
        p->scene = NULL;
        p->search = inc;
        inc = (search_list){0};
        p->open[p->open_count++] = (open_file){stored, real};
        p->include_depth++;
        p->include_count++;
        xmlDocPtr xdoc = NULL;
        char *name = attr_take(t, &a, "name");
        st = upgrade_v1_name(p, &name);
        if (st == PBDR_OK)
            st = read_tree(p, text, size, &xdoc);
        if (st == PBDR_OK)
            st = parse_included_root(p, xmlDocGetRootElement(xdoc), owner, name, file, line, depth);
        free(name);
        xmlFreeDoc(xdoc);
        p->upgrade_v1 = upgrade_v1;
        p->open_count--;
        p->include_depth--;
        search_free(&p->search);
        p->file = file;
        p->dir = file_dir;
        p->scene = scene;
        p->search = search;
    }
    free(text);
    free(dir);
    free(path);
    free(real);
    search_free(&inc);
    attrs_free(&a);
    return st;
}

static pbdr_status parse_element(parser *p, const xmlNode *el, xml_node *owner, int depth)
{
    int line = line_of(el);
    if (depth > XML_MAX_DEPTH)
        return fail_at(p, line, PBDR_ERROR_LIMIT, "elements nested deeper than %d levels", XML_MAX_DEPTH);
    const tag_info *t = el->ns ? NULL : find_tag(el_name(el));
    if (!t)
        return fail_at(p, line, PBDR_ERROR_PARSE, "unknown tag <%s%s%.100s>",
                       el->ns && el->ns->prefix ? (const char *)el->ns->prefix : "",
                       el->ns && el->ns->prefix ? ":" : "", el_name(el));
    switch (t->kind) {
    case TAG_SCENE:
        return fail_at(p, line, PBDR_ERROR_PARSE, "<scene> can only be the root element");
    case TAG_OBJECT:
        return parse_object(p, el, t, owner, depth, NULL, 0);
    case TAG_PROPERTY:
        return parse_property(p, el, t, owner, depth);
    case TAG_TRANSFORM_OP:
        return fail_at(p, line, PBDR_ERROR_PARSE, "<%s> can only occur inside a <transform>", t->name);
    case TAG_REF:
        return parse_ref(p, el, t, owner);
    case TAG_DEFAULT:
        return parse_default(p, el, t);
    case TAG_ALIAS:
        return parse_alias(p, el, t);
    case TAG_INCLUDE:
        return parse_include(p, el, t, owner, depth);
    case TAG_PATH:
        return parse_path(p, el, t);
    }
    return fail_at(p, line, PBDR_ERROR_INTERNAL, "unhandled tag <%s>", t->name);
}

/* "X.Y.Z" (Mitsuba splits on periods and blanks into exactly three numbers). */
static pbdr_status parse_version(parser *p, int line, const char *text, int version[3])
{
    unsigned long part[3];
    int n = 0;
    const char *s = text;
    for (;;) {
        while (*s == '.' || *s == ' ')
            s++;
        if (!*s)
            break;
        if (n == 3 || !isdigit((unsigned char)*s))
            n = 4;
        if (n == 4)
            break;
        char *end = NULL;
        errno = 0;
        part[n++] = strtoul(s, &end, 10);
        if (errno || part[n - 1] > INT_MAX || (*end && *end != '.' && *end != ' ')) {
            n = 4;
            break;
        }
        s = end;
    }
    if (n != 3)
        return fail_at(p, line, PBDR_ERROR_PARSE, "cannot parse the scene version '%.100s' (expected X.Y.Z)", text);
    for (int i = 0; i < 3; i++)
        version[i] = (int)part[i];
    return PBDR_OK;
}

static pbdr_status resolve_refs(parser *p)
{
    for (size_t i = 0; i < p->ref_count; i++) {
        const pending_ref *r = &p->refs[i];
        const id_entry *e = id_find(p, r->id);
        if (!e)
            return pbdr_fail(p->ctx, PBDR_ERROR_PARSE, "%s:%d: <ref>: no object has the id '%.200s'", r->file,
                             r->line, r->id);
        r->owner->children[r->child].node = e->node;
    }
    return PBDR_OK;
}

/* Refs may point forwards, so a ref can close a loop (an object containing
 * itself); walk the graph depth-first without recursion. */
static pbdr_status check_cycles(parser *p)
{
    typedef struct frame { node_slot *slot; size_t next; } frame;
    frame *stack = malloc((p->store->count + 1) * sizeof *stack);
    if (!stack)
        return out_of_memory(p);
    size_t top = 0;
    node_slot *root = (node_slot *)p->doc->root;
    root->mark = 1;
    stack[top++] = (frame){root, 0};
    pbdr_status st = PBDR_OK;
    while (top && st == PBDR_OK) {
        frame *f = &stack[top - 1];
        xml_node *n = &f->slot->node;
        if (f->next == n->child_count) {
            f->slot->mark = 2;
            top--;
            continue;
        }
        const xml_child *c = &n->children[f->next++];
        node_slot *s = (node_slot *)c->node;
        if (s->mark == 1)
            st = pbdr_fail(p->ctx, PBDR_ERROR_PARSE,
                           "%s:%d: <ref id='%.200s'> makes a cycle: the object contains itself", c->file, c->line,
                           c->node->id ? c->node->id : "");
        else if (s->mark == 0) {
            s->mark = 1;
            stack[top++] = (frame){s, 0};
        }
    }
    free(stack);
    return st;
}

static pbdr_status parse_root(parser *p, const xmlNode *el)
{
    int line = line_of(el);
    if (el->ns || strcmp(el_name(el), "scene") != 0)
        return fail_at(p, line, PBDR_ERROR_PARSE, "the root element must be <scene>, not <%.100s>", el_name(el));
    const tag_info *t = find_tag("scene");
    attr_values a;
    const char *version;
    pbdr_status st = attrs_read(p, el, t, &a);
    if (st != PBDR_OK)
        return st;
    st = require_attr(p, el, t, &a, "version", &version);
    int v[3];
    if (st == PBDR_OK)
        st = parse_version(p, line, version, v);
    attrs_free(&a);
    if (st == PBDR_OK) {
        p->doc->version_major = v[0];
        p->doc->version_minor = v[1];
        p->doc->version_patch = v[2];
        p->upgrade_v1 = v[0] < 2;
        p->scene = el;
    }
    if (st == PBDR_OK && !(p->doc->root = node_new(p, "scene", line)))
        st = out_of_memory(p);
    if (st == PBDR_OK)
        st = parse_object_body(p, el, p->doc->root, 0);
    if (st == PBDR_OK)
        st = resolve_refs(p);
    if (st == PBDR_OK)
        st = check_cycles(p);
    return st;
}

/* ---- libxml2 ------------------------------------------------------------ */

typedef struct xml_error_capture {
    int have;
    int line;
    char message[512];
} xml_error_capture;

/* Structured error handler of one parser context (no global handler): keeps
 * the first error, which is the one that explains a malformed file. */
static void capture_xml_error(void *data, xmlErrorPtr err)
{
    xmlParserCtxtPtr pc = data;
    xml_error_capture *cap = pc ? pc->_private : NULL;
    if (!cap || !err || cap->have || err->level < XML_ERR_ERROR)
        return;
    cap->have = 1;
    cap->line = err->line;
    snprintf(cap->message, sizeof cap->message, "%s", err->message ? err->message : "malformed XML");
    size_t n = strlen(cap->message);
    while (n && isspace((unsigned char)cap->message[n - 1]))
        cap->message[--n] = '\0';
}

static pthread_once_t libxml_once = PTHREAD_ONCE_INIT;

static void libxml_init(void)
{
    xmlInitParser(); /* not safe to run concurrently the first time: done once */
}

/* Tokenises text with libxml2 into *out (the caller frees it with
 * xmlFreeDoc): no network, no DTD loading, no entity substitution. */
static pbdr_status read_tree(parser *p, const char *text, size_t size, xmlDocPtr *out)
{
    *out = NULL;
    size_t blank = 0;
    while (blank < size && isspace((unsigned char)text[blank]))
        blank++;
    if (blank == size)
        return fail_at(p, 1, PBDR_ERROR_PARSE, "empty document (no <scene> element)");
    pthread_once(&libxml_once, libxml_init);
    xmlParserCtxtPtr pc = xmlNewParserCtxt();
    if (!pc)
        return out_of_memory(p);
    xml_error_capture cap = {0};
    pc->_private = &cap;
    pc->sax->serror = capture_xml_error;
    int options = XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING | XML_PARSE_BIG_LINES |
                  XML_PARSE_NOCDATA;
    xmlDocPtr xdoc = xmlCtxtReadMemory(pc, text, (int)size, NULL, NULL, options);
    pbdr_status st = PBDR_OK;
    if (!xdoc || !pc->wellFormed)
        st = fail_at(p, cap.have ? cap.line : 1, PBDR_ERROR_PARSE, "%s", cap.have ? cap.message : "malformed XML");
    else if (xdoc->intSubset || xdoc->extSubset)
        st = fail_at(p, 1, PBDR_ERROR_UNSUPPORTED, "document type declarations (<!DOCTYPE>) are not supported");
    else if (!xmlDocGetRootElement(xdoc))
        st = fail_at(p, 1, PBDR_ERROR_PARSE, "no root element");
    xmlFreeParserCtxt(pc);
    if (st != PBDR_OK) {
        xmlFreeDoc(xdoc);
        return st;
    }
    *out = xdoc;
    return PBDR_OK;
}

static pbdr_status parse_text(parser *p, const char *text, size_t size)
{
    if (size > XML_MAX_FILE_BYTES)
        return pbdr_fail(p->ctx, PBDR_ERROR_LIMIT, "%s: document is more than %zu bytes", p->file,
                         XML_MAX_FILE_BYTES);
    p->bytes_read = size;
    xmlDocPtr xdoc = NULL;
    pbdr_status st = read_tree(p, text, size, &xdoc);
    if (st == PBDR_OK)
        st = parse_root(p, xmlDocGetRootElement(xdoc));
    xmlFreeDoc(xdoc);
    return st;
}

/* real: the canonical path of the scene file (taken over), NULL for a string. */
static pbdr_status parse_document(pbdr_context *ctx, const char *file, char *real, const char *base_dir,
                                  const char *text, size_t size, const xml_define *defines, size_t define_count,
                                  xml_document *doc)
{
    parser p = {.ctx = ctx, .doc = doc};
    pbdr_status st = PBDR_OK;
    doc->file = strdup(file);
    doc->base_dir = strdup(base_dir);
    doc->priv = p.store = calloc(1, sizeof *p.store);
    p.file = doc->file ? doc->file : file;
    p.dir = doc->base_dir ? doc->base_dir : base_dir;
    if (real)
        p.open[p.open_count++] = (open_file){p.file, real};
    p.c_locale = newlocale(LC_NUMERIC_MASK, "C", (locale_t)0);
    /* Mitsuba's loader puts the scene's folder on the search path first */
    if (!doc->file || !doc->base_dir || !p.store || p.c_locale == (locale_t)0 ||
        !search_prepend(&p.search, strdup(base_dir), &(search_list){0}))
        st = out_of_memory(&p);
    for (size_t i = 0; st == PBDR_OK && i < define_count; i++) {
        if (!defines[i].name || !defines[i].name[0] || !defines[i].value)
            st = pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "%s: define %zu has no name or value", p.file, i);
        else
            st = define_set(&p, defines[i].name, defines[i].value, 1);
    }
    if (st == PBDR_OK)
        st = parse_text(&p, text, size);

    if (p.c_locale != (locale_t)0)
        freelocale(p.c_locale);
    for (size_t i = 0; i < p.define_count; i++) {
        free(p.defines[i].name);
        free(p.defines[i].value);
    }
    free(p.defines);
    for (size_t i = 0; i < p.id_cap; i++)
        free(p.ids[i].id);
    free(p.ids);
    for (size_t i = 0; i < p.ref_count; i++)
        free(p.refs[i].id);
    free(p.refs);
    free(real);
    if (st != PBDR_OK) {
        search_free(&p.search);
        xml_document_free(doc);
        return st;
    }
    doc->search_path = p.search.dirs;
    doc->search_path_count = p.search.count;
    for (size_t i = 0; i < p.store->count; i++)
        p.store->slots[i]->mark = 0;
    return PBDR_OK;
}

/* ---- public: parsing ---------------------------------------------------- */

pbdr_status xml_parse_file(pbdr_context *ctx, const char *path, const xml_define *defines,
                           size_t define_count, xml_document *doc)
{
    if (!doc)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "xml_parse_file: no document");
    memset(doc, 0, sizeof *doc);
    if (!path)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "xml_parse_file: no path");
    char *text = NULL;
    size_t size = 0;
    pbdr_status st = file_read_all(ctx, path, XML_MAX_FILE_BYTES, &text, &size);
    if (st != PBDR_OK)
        return st;
    char *dir = path_dirname(path);
    if (!dir)
        st = pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", path);
    else
        st = parse_document(ctx, path, realpath(path, NULL), dir, text, size, defines, define_count, doc);
    free(dir);
    free(text);
    return st;
}

pbdr_status xml_parse_string(pbdr_context *ctx, const char *text, const char *base_dir,
                             const xml_define *defines, size_t define_count, xml_document *doc)
{
    if (!doc)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "xml_parse_string: no document");
    memset(doc, 0, sizeof *doc);
    if (!text)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "xml_parse_string: no text");
    size_t size = strnlen(text, XML_MAX_FILE_BYTES + 1);
    if (size > XML_MAX_FILE_BYTES)
        return pbdr_fail(ctx, PBDR_ERROR_LIMIT, "<string>: document is more than %zu bytes", XML_MAX_FILE_BYTES);
    return parse_document(ctx, "<string>", NULL, base_dir ? base_dir : ".", text, size, defines, define_count, doc);
}

void xml_document_free(xml_document *doc)
{
    if (!doc)
        return;
    xml_store *s = doc->priv;
    if (s) {
        for (size_t i = 0; i < s->count; i++) {
            node_free(&s->slots[i]->node);
            free(s->slots[i]);
        }
        free(s->slots);
        for (size_t i = 0; i < s->file_count; i++)
            free(s->files[i]);
        free(s->files);
        free(s);
    }
    for (size_t i = 0; i < doc->search_path_count; i++)
        free(doc->search_path[i]);
    free(doc->search_path);
    free(doc->file);
    free(doc->base_dir);
    memset(doc, 0, sizeof *doc);
}

/* ---- public: queries ---------------------------------------------------- */

xml_query xml_query_begin(pbdr_context *ctx, const xml_document *doc, xml_node *node)
{
    return (xml_query){ctx, doc, node, PBDR_OK};
}

static xml_prop *prop_find(const xml_query *q, const char *name)
{
    for (size_t i = 0; i < q->node->prop_count; i++)
        if (strcmp(q->node->props[i].name, name) == 0)
            return &q->node->props[i];
    return NULL;
}

static pbdr_status query_fail_v(xml_query *q, int line, pbdr_status st, const char *sep,
                                const char *fmt, va_list ap)
{
    if (q->status != PBDR_OK)
        return q->status;
    char msg[PBDR_ERROR_SIZE], label[160];
    vsnprintf(msg, sizeof msg, fmt, ap);
    node_label(q->node, label, sizeof label);
    pbdr_fail(q->ctx, st, "%s:%d: %s%s%s", q->node->file ? q->node->file : "?", line, label, sep, msg);
    q->status = st;
    return st;
}

static pbdr_status query_fail_at(xml_query *q, int line, pbdr_status st, const char *sep, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));

static pbdr_status query_fail_at(xml_query *q, int line, pbdr_status st, const char *sep, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    query_fail_v(q, line, st, sep, fmt, ap);
    va_end(ap);
    return q->status;
}

pbdr_status xml_query_fail(xml_query *q, pbdr_status st, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    query_fail_v(q, q->node->line, st, ": ", fmt, ap);
    va_end(ap);
    return q->status;
}

/* The property to read, or NULL when absent, of the wrong type (error
 * recorded) or when an earlier error stuck. */
static xml_prop *query_prop(xml_query *q, const char *name, unsigned accepted, const char *expected)
{
    if (q->status != PBDR_OK)
        return NULL;
    xml_prop *prop = prop_find(q, name);
    if (!prop)
        return NULL;
    prop->used = 1;
    if (accepted & (1u << prop->type))
        return prop;
    query_fail_at(q, prop->line, PBDR_ERROR_PARSE, ": ", "parameter '%s' must be %s, not %s", name, expected,
                  type_article(prop->type));
    return NULL;
}

#define ACCEPT(t) (1u << (t))

int xml_has(const xml_query *q, const char *name)
{
    return prop_find(q, name) != NULL;
}

double xml_float(xml_query *q, const char *name, double def)
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_FLOAT) | ACCEPT(XML_PROP_INTEGER), "a float");
    return prop ? prop->number : def;
}

int64_t xml_int(xml_query *q, const char *name, int64_t def)
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_INTEGER) | ACCEPT(XML_PROP_FLOAT), "an integer");
    if (!prop)
        return def;
    double v = prop->number;
    if (v != floor(v) || fabs(v) > 9007199254740992.0) {
        query_fail_at(q, prop->line, PBDR_ERROR_PARSE, ": ", "parameter '%s' must be an integer, not %.17g",
                      name, v);
        return def;
    }
    return (int64_t)v;
}

int xml_bool(xml_query *q, const char *name, int def)
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_BOOLEAN), "a boolean");
    return prop ? prop->number != 0 : def;
}

const char *xml_string(xml_query *q, const char *name, const char *def)
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_STRING), "a string");
    return prop ? prop->string : def;
}

static int color_query(xml_query *q, const char *name, spectrum_use use, const double def[3], double out[3])
{
    const xml_prop *prop = query_prop(q, name,
                                      ACCEPT(XML_PROP_RGB) | ACCEPT(XML_PROP_SPECTRUM) |
                                          ACCEPT(XML_PROP_FLOAT) | ACCEPT(XML_PROP_INTEGER),
                                      "an rgb, spectrum or float");
    for (int i = 0; i < 3; i++)
        out[i] = def ? def[i] : 0.0;
    if (!prop)
        return 0;
    if (prop->type == XML_PROP_SPECTRUM) {
        if (prop->spectrum.kind == SPECTRUM_BLACKBODY && use != SPECTRUM_EMISSION) {
            query_fail_at(q, prop->line, PBDR_ERROR_PARSE, ": ", "parameter '%s': a black body is a light spectrum; "
                          "it can only be an emitter's radiance, intensity or irradiance", name);
            return 0;
        }
        spectrum_to_srgb(&prop->spectrum, use, out);
        return 1;
    }
    for (int i = 0; i < 3; i++)
        out[i] = prop->type == XML_PROP_RGB ? prop->vec[i] : prop->number;
    return 1;
}

int xml_color(xml_query *q, const char *name, const double def[3], double out[3])
{
    spectrum_use use = strcmp(q->node->tag, "emitter") == 0 ? SPECTRUM_EMISSION : SPECTRUM_UNBOUNDED;
    return color_query(q, name, use, def, out);
}

int xml_reflectance(xml_query *q, const char *name, const double def[3], double out[3])
{
    return color_query(q, name, SPECTRUM_REFLECTANCE, def, out);
}

int xml_vec3(xml_query *q, const char *name, const double def[3], double out[3])
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_POINT) | ACCEPT(XML_PROP_VECTOR),
                                      "a point or vector");
    for (int i = 0; i < 3; i++)
        out[i] = prop ? prop->vec[i] : def ? def[i] : 0.0;
    return prop != NULL;
}

int xml_transform(xml_query *q, const char *name, double out[16])
{
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_TRANSFORM), "a transform");
    if (prop)
        memcpy(out, prop->matrix, sizeof prop->matrix);
    else
        matrix_identity(out);
    return prop != NULL;
}

int xml_enum(xml_query *q, const char *name, const char *const *choices, const char *def)
{
    int def_index = -1;
    for (int i = 0; def && choices[i]; i++)
        if (strcmp(choices[i], def) == 0)
            def_index = i;
    const xml_prop *prop = query_prop(q, name, ACCEPT(XML_PROP_STRING), "a string");
    if (!prop)
        return def_index;
    for (int i = 0; choices[i]; i++)
        if (strcmp(choices[i], prop->string) == 0)
            return i;
    char list[512] = "";
    for (int i = 0; choices[i]; i++)
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s'%s'", i ? ", " : "", choices[i]);
    query_fail_at(q, prop->line, PBDR_ERROR_UNSUPPORTED, ": ", "parameter '%s' must be one of %s, not '%.100s'",
                  name, list, prop->string);
    return def_index;
}

pbdr_status xml_query_end(xml_query *q)
{
    for (size_t i = 0; q->status == PBDR_OK && i < q->node->prop_count; i++) {
        const xml_prop *prop = &q->node->props[i];
        if (!prop->used)
            query_fail_at(q, prop->line, PBDR_ERROR_UNSUPPORTED, " ", "has no parameter '%s'", prop->name);
    }
    return q->status;
}

char *xml_resolve_path(const xml_document *doc, const char *name)
{
    if (!doc || !name)
        return NULL;
    char *found = resolve_in(doc->search_path, doc->search_path_count, name);
    return found ? found : path_join(doc->base_dir, name);
}
