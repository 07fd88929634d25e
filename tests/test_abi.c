/* The exported ABI of libpbdr.so (pbdr.h, "ABI"): the shared library
 * exports exactly pbdr.h's functions, and a program built against older
 * (smaller) options and stats structs keeps working (tests/abi_old_program.c). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "test.h"

#define MAX_NAMES 256

typedef struct name_set {
    char names[MAX_NAMES][64];
    int count;
} name_set;

static int has(const name_set *s, const char *name)
{
    for (int i = 0; i < s->count; i++)
        if (strcmp(s->names[i], name) == 0)
            return 1;
    return 0;
}

static void add(name_set *s, const char *name)
{
    if (s->count < MAX_NAMES && !has(s, name))
        snprintf(s->names[s->count++], sizeof s->names[0], "%s", name);
}

/* The functions pbdr.h declares: every "PBDR_API ... name(" . */
static void header_functions(name_set *s)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/include/pbdr.h", PBDR_SOURCE_DIR);
    FILE *f = fopen(path, "r");
    CHECK_MSG(f != NULL, "cannot open pbdr.h");
    if (!f)
        return;
    char line[1024];
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, "PBDR_API ", 9) != 0)
            continue;
        char *paren = strchr(line, '(');
        if (!paren)
            continue;
        char *end = paren, *start = paren;
        while (start > line && (start[-1] == '_' || (start[-1] >= 'a' && start[-1] <= 'z') ||
                                (start[-1] >= '0' && start[-1] <= '9')))
            start--;
        *end = '\0';
        add(s, start);
    }
    fclose(f);
}

/* The sanitized run builds only the suite and the command (scripts/test):
 * the shared library and the old-struct program are the release build's. */
static void skip_when_sanitized(void)
{
    if (test_sanitized())
        test_skip("the ABI is checked in the release build (the sanitized run builds no shared library)");
}

TEST(abi_exports_exactly_the_public_functions)
{
    skip_when_sanitized();
    if (system("command -v nm >/dev/null 2>&1") != 0)
        test_skip("nm missing");
    name_set header = {0}, exported = {0};
    header_functions(&header);
    CHECK_MSG(header.count > 40, "%d functions found in pbdr.h", header.count);
    char cmd[4096];
    snprintf(cmd, sizeof cmd, "nm -D --defined-only '%s/libpbdr.so'", PBDR_BUILD_DIR);
    FILE *p = popen(cmd, "r");
    CHECK(p != NULL);
    if (!p)
        return;
    char line[1024];
    int others = 0;
    while (fgets(line, sizeof line, p)) {
        char addr[64], type[8], name[512];
        if (sscanf(line, "%63s %7s %511s", addr, type, name) != 3)
            continue;
        char *at = strchr(name, '@'); /* a version node's suffix */
        if (at)
            *at = '\0';
        if (strcmp(type, "A") == 0) /* the version node itself */
            continue;
        if (strncmp(name, "pbdr_", 5) != 0) {
            if (others++ < 10)
                printf("    exported but not pbdr.h's: %s\n", name);
            continue;
        }
        add(&exported, name);
    }
    CHECK(pclose(p) == 0);
    CHECK_MSG(others == 0, "libpbdr.so exports %d symbols that are not pbdr.h's", others);
    for (int i = 0; i < header.count; i++)
        CHECK_MSG(has(&exported, header.names[i]), "pbdr.h declares %s but libpbdr.so does not export it",
                  header.names[i]);
    for (int i = 0; i < exported.count; i++)
        CHECK_MSG(has(&header, exported.names[i]), "libpbdr.so exports %s, which pbdr.h does not declare",
                  exported.names[i]);
    printf("    %d functions declared, %d exported\n", header.count, exported.count);
}

TEST(abi_program_with_older_structs_still_works)
{
    skip_when_sanitized();
    char cmd[4096], out[4096];
    snprintf(cmd, sizeof cmd, "'%s/tests/pbdr-abi-old' 2>&1", PBDR_BUILD_DIR);
    FILE *p = popen(cmd, "r");
    CHECK(p != NULL);
    if (!p)
        return;
    size_t n = fread(out, 1, sizeof out - 1, p);
    out[n] = '\0';
    int status = pclose(p);
    printf("    %s", out);
    CHECK_MSG(WIFEXITED(status) && WEXITSTATUS(status) == 0, "pbdr-abi-old failed: %s", out);
    CHECK(strstr(out, "abi ok") != NULL);
}
