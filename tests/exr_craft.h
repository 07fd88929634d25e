/* EXR files with hand-made chunks: the header and the chunk table are
 * OpenEXR's (core C API), each chunk's bytes are given here. They build the
 * chunk-level corruptions OpenEXR fixed after 3.1.5 (upstream PRs #2547,
 * #2548, #2310), for tests/test_exr_integrity.c, for fuzz-seeds
 * (tests/fuzz) and for the files of tests/bad/ made from them. */
#ifndef PBDR_TESTS_EXR_CRAFT_H
#define PBDR_TESTS_EXR_CRAFT_H

#include <stddef.h>
#include <stdint.h>

/* The image every crafted file holds: 8 x 20 pixels of float R, G, B. */
#define EXR_CRAFT_WIDTH 8
#define EXR_CRAFT_HEIGHT 20
float exr_craft_value(int x, int y, int c);

typedef enum exr_craft_case {
    EXR_CRAFT_VALID_ZIP,        /* control: ZIP, chunk 0 properly compressed, chunk 1 raw */
    EXR_CRAFT_VALID_PXR24,      /* control: PXR24, chunk 0 properly compressed (24-bit floats) */
    EXR_CRAFT_NONE_SHORT,       /* NO_COMPRESSION, chunk 0 holds half the bytes of its pixels (#2548) */
    EXR_CRAFT_ZIP_SHORT,        /* ZIP, chunk 0 a complete zlib stream of half its bytes (#2547) */
    EXR_CRAFT_ZIPS_SHORT,       /* ZIPS (one line a chunk), the same for line 0 (#2547) */
    EXR_CRAFT_PXR24_SHORT,      /* PXR24, chunk 0 a complete zlib stream one line short (#2310) */
    EXR_CRAFT_COUNT
} exr_craft_case;

/* The file's name in tests/bad/ and in the fuzz seeds ("exr_zip_short_inflate.exr", ...). */
const char *exr_craft_name(exr_craft_case c);

/* The EXR ZIP coding's byte reordering and delta step before zlib (the
 * format's definition, written here independently of core/image.c). */
void exr_craft_zip_predict(const uint8_t *raw, uint8_t *out, size_t n);

/* Writes the case's file; returns 0 on success, else -1 (with a message on stderr). */
int exr_craft_write(const char *path, exr_craft_case c);

#endif
