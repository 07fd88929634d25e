/* EXR files that are right whatever OpenEXR is installed (issue 19).
 *
 * Writing: OpenEXR 3.1.5's ZIP encoder stores a chunk whose zlib stream is
 * exactly as long as the raw chunk as if it were compressed, so readers take
 * the zlib bytes for pixels (openexr#2306). The regression test builds such
 * a chunk from a noise image (searched from seeds, no stored blob), writes it
 * through pbdr and reads it back with OpenEXR's own decoder, bit for bit; on
 * an OpenEXR with the bug, the library's own encoder is shown to fail on the
 * same image, so the test data really hits it. pbdr's files are also read by
 * the openexr tools (exrheader, exrinfo) and by OpenImageIO (OpenEXR's C++
 * library), when those are installed.
 *
 * Reading: chunks OpenEXR fixed after 3.1.5 (short zlib inflates for ZIP,
 * ZIPS and PXR24; NO_COMPRESSION chunks with short packed sizes) are refused
 * by pbdr's own checks, and well-formed ZIP and PXR24 chunks still read. */
#include "test.h"

#include <stdint.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <openexr.h>
#include <zlib.h>

#include "core/context.h"
#include "core/fileio.h"
#include "core/image.h"
#include "exr_craft.h"

/* ------------------------------------------------------------ helpers */

static uint64_t rng_state;
static double rng_uniform(void)
{
    rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(rng_state >> 11) * 0x1p-53;
}

/* The raw bytes of a chunk of img (rows [y0, y0 + rows)), as the EXR ZIP
 * coding sees them: per line, the channels in alphabetical order, each a
 * line of little-endian floats. */
static const char *const rgb_names[3] = {"B", "G", "R"};
static const int rgb_source[3] = {2, 1, 0};

static size_t pack_rgb_chunk(const image *img, int y0, int rows, uint8_t *out)
{
    size_t n = 0;
    for (int y = y0; y < y0 + rows; y++)
        for (int c = 0; c < 3; c++)
            for (int x = 0; x < img->width; x++, n += 4) {
                float v = img->data[((size_t)y * img->width + x) * 3 + rgb_source[c]];
                memcpy(out + n, &v, 4); /* little-endian host */
            }
    return n;
}

/* The size OpenEXR's ZIP encoder gets for that chunk: the format's
 * predictor, then zlib at the library's level. */
static size_t zip_size(const uint8_t *raw, size_t n, int level)
{
    uint8_t *pred = malloc(n);
    uLongf size = compressBound(n);
    uint8_t *z = malloc(size);
    exr_craft_zip_predict(raw, pred, n);
    int rv = compress2(z, &size, pred, n, level < 0 ? Z_DEFAULT_COMPRESSION : level);
    free(pred);
    free(z);
    return rv == Z_OK ? size : 0;
}

enum { EQ_WIDTH = 64, EQ_LINES = 16 };

/* Fills rows [y0, y0 + 16) of img (RGB, width 64) with noise whose chunk
 * zlib-compresses to exactly its raw size. A sample is 0.5 with
 * probability q, else uniform in [0, 1): q = 0 does not compress at all
 * (zlib stores the chunk, 11 bytes longer), q = 0.1 saves about 200 bytes;
 * q is nudged towards the crossing after every seed until one hits it
 * exactly (about one seed in 15 there). Returns the seeds tried, or -1. */
static int fill_equal_size_chunk(image *img, int y0, int level)
{
    size_t raw_size = (size_t)EQ_LINES * EQ_WIDTH * 3 * sizeof(float);
    uint8_t *raw = malloc(raw_size);
    double q = 0.03;
    for (int seed = 1; seed <= 20000; seed++) {
        rng_state = (uint64_t)seed * 0x9e3779b97f4a7c15ull;
        for (int y = y0; y < y0 + EQ_LINES; y++)
            for (int i = 0; i < EQ_WIDTH * 3; i++)
                img->data[(size_t)y * EQ_WIDTH * 3 + i] = rng_uniform() < q ? 0.5f : (float)rng_uniform();
        size_t n = pack_rgb_chunk(img, y0, EQ_LINES, raw), z = zip_size(raw, n, level);
        if (z == raw_size) {
            free(raw);
            return seed;
        }
        q += z > raw_size ? 0.0005 : -0.0005;
    }
    free(raw);
    return -1;
}

/* An RGB image of width 64 whose chunk `equal_chunk` (16 lines) compresses
 * to exactly its raw size; the other lines are smooth (they compress). */
static void make_equal_size_image(image *img, int height, int equal_chunk, int level)
{
    pbdr_context *ctx = test_context(1);
    REQUIRE_OK(ctx, image_alloc(ctx, img, EQ_WIDTH, height, 3));
    for (int y = 0; y < height; y++)
        for (int x = 0; x < EQ_WIDTH; x++)
            for (int c = 0; c < 3; c++)
                img->data[((size_t)y * EQ_WIDTH + x) * 3 + c] = 0.25f * (float)c + (float)(x + y) / 128.0f;
    int seeds = fill_equal_size_chunk(img, equal_chunk * EQ_LINES, level);
    CHECK_MSG(seeds > 0, "no seed gave a chunk that compresses to exactly its raw size");
    if (seeds <= 0)
        exit(1);
    printf("    chunk %d: zlib output equals the raw %d bytes after %d seeds\n", equal_chunk,
           EQ_LINES * EQ_WIDTH * 3 * 4, seeds);
    pbdr_context_release(ctx);
}

static int library_zip_level(void)
{
    int level = -1;
    exr_get_default_zip_compression_level(&level);
    return level;
}

/* Decodes a scanline EXR of float R, G, B channels with OpenEXR's own
 * default decode pipeline (no pbdr code) into out (interleaved RGB).
 * Returns 0 on success. */
static int openexr_decode_rgb(const char *path, image *out)
{
    exr_context_t f = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    if (exr_start_read(&f, path, &init) != EXR_ERR_SUCCESS)
        return -1;
    exr_attr_box2i_t dw;
    int32_t lines = 0;
    exr_result_t rv = exr_get_data_window(f, 0, &dw);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_get_scanlines_per_chunk(f, 0, &lines);
    int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
    pbdr_context *ctx = test_context(1);
    if (rv != EXR_ERR_SUCCESS || image_alloc(ctx, out, w, h, 3) != PBDR_OK) {
        pbdr_context_release(ctx);
        exr_finish(&f);
        return -1;
    }
    pbdr_context_release(ctx);
    float *planes = malloc((size_t)w * h * 3 * sizeof(float));
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    int ready = 0;
    for (int y = dw.min.y; y <= dw.max.y && rv == EXR_ERR_SUCCESS; y += lines) {
        exr_chunk_info_t ci;
        rv = exr_read_scanline_chunk_info(f, 0, y, &ci);
        if (rv != EXR_ERR_SUCCESS)
            break;
        rv = ready ? exr_decoding_update(f, 0, &ci, &dec) : exr_decoding_initialize(f, 0, &ci, &dec);
        if (rv != EXR_ERR_SUCCESS)
            break;
        ready = 1;
        for (int c = 0; c < dec.channel_count; c++) {
            exr_coding_channel_info_t *ch = &dec.channels[c];
            int k = ch->channel_name[0] == 'R' ? 0 : ch->channel_name[0] == 'G' ? 1 : 2;
            ch->decode_to_ptr = (uint8_t *)(planes + ((size_t)k * h + (size_t)(ci.start_y - dw.min.y)) * w);
            ch->user_pixel_stride = 4;
            ch->user_line_stride = 4 * w;
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->user_bytes_per_element = 4;
        }
        rv = exr_decoding_choose_default_routines(f, 0, &dec);
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_decoding_run(f, 0, &dec);
    }
    if (ready)
        exr_decoding_destroy(f, &dec);
    exr_finish(&f);
    for (size_t i = 0; i < (size_t)w * h; i++)
        for (int k = 0; k < 3; k++)
            out->data[i * 3 + k] = planes[(size_t)k * w * h + i];
    free(planes);
    return rv == EXR_ERR_SUCCESS ? 0 : -1;
}

/* Writes img (RGB float) with OpenEXR's own ZIP encoder (the pipeline's
 * default routines), as pbdr did before issue 19. */
static void openexr_encode_rgb_zip(const char *path, const image *img)
{
    exr_context_t f = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    CHECK(exr_start_write(&f, path, EXR_WRITE_FILE_DIRECTLY, &init) == EXR_ERR_SUCCESS);
    int part = 0, lines = 0;
    CHECK(exr_add_part(f, "", EXR_STORAGE_SCANLINE, &part) == EXR_ERR_SUCCESS);
    CHECK(exr_initialize_required_attr_simple(f, part, img->width, img->height, EXR_COMPRESSION_ZIP) ==
          EXR_ERR_SUCCESS);
    for (int k = 0; k < 3; k++)
        CHECK(exr_add_channel(f, part, rgb_names[k], EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LINEAR, 1, 1) ==
              EXR_ERR_SUCCESS);
    CHECK(exr_write_header(f) == EXR_ERR_SUCCESS);
    CHECK(exr_get_scanlines_per_chunk(f, part, &lines) == EXR_ERR_SUCCESS);
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int ready = 0;
    for (int y = 0; y < img->height; y += lines) {
        exr_chunk_info_t ci;
        CHECK(exr_write_scanline_chunk_info(f, part, y, &ci) == EXR_ERR_SUCCESS);
        CHECK((ready ? exr_encoding_update(f, part, &ci, &enc) : exr_encoding_initialize(f, part, &ci, &enc)) ==
              EXR_ERR_SUCCESS);
        ready = 1;
        for (int c = 0; c < enc.channel_count; c++) {
            exr_coding_channel_info_t *ch = &enc.channels[c];
            int k = ch->channel_name[0] == 'R' ? 0 : ch->channel_name[0] == 'G' ? 1 : 2;
            ch->encode_from_ptr = (const uint8_t *)(img->data + (size_t)y * img->width * 3 + k);
            ch->user_pixel_stride = 12;
            ch->user_line_stride = 12 * img->width;
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->user_bytes_per_element = 4;
        }
        CHECK(exr_encoding_choose_default_routines(f, part, &enc) == EXR_ERR_SUCCESS);
        CHECK(exr_encoding_run(f, part, &enc) == EXR_ERR_SUCCESS);
    }
    if (ready)
        exr_encoding_destroy(f, &enc);
    CHECK(exr_finish(&f) == EXR_ERR_SUCCESS);
}

/* Pixels that differ bit for bit (reporting the first few). */
static int count_differences(const image *a, const image *b, const char *what)
{
    size_t n = (size_t)a->width * a->height * a->channels;
    int bad = 0;
    for (size_t i = 0; i < n; i++)
        if (memcmp(&a->data[i], &b->data[i], sizeof(float)) != 0 && bad++ < 3)
            printf("    %s: sample %zu (row %zu) is %.9g, was %.9g\n", what, i, i / (size_t)(a->width * a->channels),
                   (double)b->data[i], (double)a->data[i]);
    return bad;
}

/* Packed and unpacked size of the scanline chunk starting at line y. */
static void chunk_sizes(const char *path, int y, uint64_t *packed, uint64_t *unpacked)
{
    exr_context_t f = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    exr_chunk_info_t ci;
    *packed = *unpacked = 0;
    if (exr_start_read(&f, path, &init) == EXR_ERR_SUCCESS && exr_read_scanline_chunk_info(f, 0, y, &ci) ==
                                                                   EXR_ERR_SUCCESS) {
        *packed = ci.packed_size;
        *unpacked = ci.unpacked_size;
    }
    exr_finish(&f);
}

static int library_has_equal_size_bug(void)
{
    int major = 0, minor = 0, patch = 0;
    exr_get_library_version(&major, &minor, &patch, NULL);
    /* Fixed by PR #2307, first released in 3.4.8. */
    return major < 3 || (major == 3 && (minor < 4 || (minor == 4 && patch < 8)));
}

/* ------------------------------------------------------------- writing */

TEST(exr_equal_size_chunk_written_bit_exact)
{
    int level = library_zip_level();
    image img;
    make_equal_size_image(&img, 48, 1, level);
    pbdr_context *ctx = test_context(1);
    const char *path = test_path("equal.exr");
    REQUIRE_OK(ctx, image_write(ctx, path, &img));

    /* The chunk went in raw; its neighbours compressed. */
    uint64_t packed, unpacked;
    chunk_sizes(path, 16, &packed, &unpacked);
    CHECK_MSG(packed == unpacked && unpacked == 16u * 64 * 12, "chunk 1: packed %llu, unpacked %llu",
              (unsigned long long)packed, (unsigned long long)unpacked);
    chunk_sizes(path, 0, &packed, &unpacked);
    CHECK(packed < unpacked);

    /* OpenEXR's own decoder reads what was written, bit for bit. */
    image back;
    CHECK(openexr_decode_rgb(path, &back) == 0);
    CHECK(back.width == img.width && back.height == img.height);
    if (back.width == img.width && back.height == img.height)
        CHECK(count_differences(&img, &back, "pbdr's file") == 0);
    image_free(&back);

    /* The same image through the library's own encoder: on an OpenEXR
     * with the bug, rows 16-31 come back as zlib bytes taken for floats. */
    const char *lib = test_path("library.exr");
    openexr_encode_rgb_zip(lib, &img);
    CHECK(openexr_decode_rgb(lib, &back) == 0);
    int wrong = back.data ? count_differences(&img, &back, "OpenEXR's own ZIP encoder") : -1;
    int major = 0, minor = 0, patch = 0;
    exr_get_library_version(&major, &minor, &patch, NULL);
    printf("    OpenEXR %d.%d.%d's own ZIP encoder: %d of %d samples wrong\n", major, minor, patch, wrong,
           img.width * img.height * 3);
    if (library_has_equal_size_bug())
        CHECK_MSG(wrong > 0, "this OpenEXR should mis-store the chunk (openexr#2306): the test data missed the bug");
    else
        CHECK(wrong == 0);
    image_free(&back);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* Chunks that zlib cannot shrink are stored raw; the rest compressed; all
 * read back exactly (pbdr's reader and OpenEXR's). */
TEST(exr_incompressible_chunks_stored_raw)
{
    pbdr_context *ctx = test_context(1);
    image img;
    REQUIRE_OK(ctx, image_alloc(ctx, &img, 37, 40, 3));
    rng_state = 99;
    for (int y = 0; y < 40; y++)
        for (int i = 0; i < 37 * 3; i++) {
            uint32_t bits = (uint32_t)(rng_uniform() * 4294967296.0);
            float noise;
            memcpy(&noise, &bits, 4);
            if (!isfinite(noise))
                noise = 1.0f;
            img.data[y * 37 * 3 + i] = y < 16 ? noise : (float)(i % 7);
        }
    const char *path = test_path("noise.exr");
    REQUIRE_OK(ctx, image_write(ctx, path, &img));
    uint64_t packed, unpacked;
    chunk_sizes(path, 0, &packed, &unpacked);
    CHECK_MSG(packed == unpacked, "noise chunk: packed %llu, unpacked %llu", (unsigned long long)packed,
              (unsigned long long)unpacked);
    chunk_sizes(path, 16, &packed, &unpacked);
    CHECK(packed < unpacked / 4);
    chunk_sizes(path, 32, &packed, &unpacked);
    CHECK(packed < unpacked && unpacked == 8u * 37 * 12);
    image back;
    REQUIRE_OK(ctx, image_read(ctx, path, &back));
    CHECK(count_differences(&img, &back, "pbdr's reader") == 0);
    image_free(&back);
    CHECK(openexr_decode_rgb(path, &back) == 0);
    if (back.data)
        CHECK(count_differences(&img, &back, "OpenEXR's decoder") == 0);
    image_free(&back);
    image_free(&img);
    pbdr_context_release(ctx);
}

/* Runs a shell command; its output goes to the file out. Returns the exit status. */
static int run_shell(const char *cmd, const char *out)
{
    char full[8192];
    snprintf(full, sizeof full, "%s > '%s' 2>&1", cmd, out);
    int status = system(full);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

/* The files of the two reader tests below: the equal-size image, a gray one
 * and an RGBA one. */
static void write_reader_test_files(const char *paths[3], image imgs[3])
{
    pbdr_context *ctx = test_context(1);
    make_equal_size_image(&imgs[0], 40, 0, library_zip_level());
    for (int k = 1; k < 3; k++) {
        int channels = k == 1 ? 1 : 4;
        REQUIRE_OK(ctx, image_alloc(ctx, &imgs[k], 23, 19, channels));
        for (int i = 0; i < 23 * 19 * channels; i++)
            imgs[k].data[i] = (float)((i * 37) % 101) / 7.0f - 3.0f;
    }
    paths[0] = test_path("equal_rgb.exr");
    paths[1] = test_path("gray.exr");
    paths[2] = test_path("rgba.exr");
    for (int k = 0; k < 3; k++)
        REQUIRE_OK(ctx, image_write(ctx, paths[k], &imgs[k]));
    pbdr_context_release(ctx);
}

TEST(exr_written_files_read_by_openexr_tools)
{
    if (access("/usr/bin/exrheader", X_OK) != 0 || access("/usr/bin/exrinfo", X_OK) != 0)
        test_skip("exrheader/exrinfo not installed (Debian package openexr)");
    const char *paths[3];
    image imgs[3];
    write_reader_test_files(paths, imgs);
    const char *log = test_path("tool.txt");
    for (int k = 0; k < 3; k++) {
        char cmd[4096];
        snprintf(cmd, sizeof cmd, "/usr/bin/exrheader '%s'", paths[k]);
        CHECK_MSG(run_shell(cmd, log) == 0, "exrheader %s failed", paths[k]);
        char *text = NULL;
        size_t n;
        CHECK(file_read_all(NULL, log, 1 << 20, &text, &n) == PBDR_OK);
        CHECK_MSG(text && strstr(text, "zip") && strstr(text, "dataWindow"), "exrheader said: %s", text);
        free(text);
        snprintf(cmd, sizeof cmd, "/usr/bin/exrinfo --verbose --all-metadata --strict '%s'", paths[k]);
        CHECK_MSG(run_shell(cmd, log) == 0, "exrinfo %s failed", paths[k]);
        image_free(&imgs[k]);
    }
}

/* OpenImageIO reads EXR through OpenEXR's C++ library: a second,
 * independent decoder. Each value must come back bit for bit. */
TEST(exr_written_files_read_by_openimageio)
{
    if (access("/usr/bin/python3", X_OK) != 0 ||
        system("/usr/bin/python3 -c 'import OpenImageIO, numpy' >/dev/null 2>&1") != 0)
        test_skip("Python's OpenImageIO or NumPy not installed (Debian packages python3-openimageio, python3-numpy)");
    const char *paths[3];
    image imgs[3];
    write_reader_test_files(paths, imgs);
    const char *script = test_path("compare.py");
    static const char compare_py[] =
        "import sys\n"
        "import numpy as np\n"
        "import OpenImageIO as oiio\n"
        "exr, raw, w, h, names = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]\n"
        "inp = oiio.ImageInput.open(exr)\n"
        "if inp is None:\n"
        "    sys.exit('cannot open: ' + oiio.geterror())\n"
        "spec = inp.spec()\n"
        "pix = inp.read_image(oiio.FLOAT)\n"
        "if pix is None:\n"
        "    sys.exit('cannot read: ' + inp.geterror())\n"
        "if (spec.width, spec.height, spec.nchannels) != (w, h, len(names)):\n"
        "    sys.exit('size %dx%dx%d' % (spec.width, spec.height, spec.nchannels))\n"
        "want = np.fromfile(raw, dtype='<f4').reshape(h, w, len(names))\n"
        "pix = np.asarray(pix, dtype=np.float32).reshape(h, w, spec.nchannels)\n"
        "for k, name in enumerate(names):\n"
        "    got = pix[:, :, list(spec.channelnames).index(name)]\n"
        "    bad = np.argwhere(got.view(np.uint32) != want[:, :, k].view(np.uint32))\n"
        "    if len(bad):\n"
        "        y, x = bad[0]\n"
        "        sys.exit('%s: %d samples differ, first (%d, %d): %r, not %r' % (name, len(bad), x, y,\n"
        "                 float(got[y, x]), float(want[y, x, k])))\n";
    test_write_bytes(script, compare_py, sizeof compare_py - 1);
    static const char *const names[3] = {"RGB", "Y", "RGBA"};
    for (int k = 0; k < 3; k++) {
        char raw[4096], cmd[16384];
        snprintf(raw, sizeof raw, "%s.f32", paths[k]);
        test_write_bytes(raw, imgs[k].data, (size_t)imgs[k].width * imgs[k].height * imgs[k].channels * 4);
        snprintf(cmd, sizeof cmd, "/usr/bin/python3 '%s' '%s' '%s' %d %d %s", script, paths[k], raw, imgs[k].width,
                 imgs[k].height, names[k]);
        const char *log = test_path("oiio.txt");
        int rc = run_shell(cmd, log);
        char *text = NULL;
        size_t n;
        file_read_all(NULL, log, 1 << 20, &text, &n);
        CHECK_MSG(rc == 0, "OpenImageIO on %s: %s", paths[k], text ? text : "");
        free(text);
        image_free(&imgs[k]);
    }
}

/* ------------------------------------------------------------- reading */

/* The well-formed files of exr_craft read exactly. */
TEST(exr_read_crafted_zip_and_pxr24_chunks)
{
    pbdr_context *ctx = test_context(1);
    const exr_craft_case cases[2] = {EXR_CRAFT_VALID_ZIP, EXR_CRAFT_VALID_PXR24};
    for (int k = 0; k < 2; k++) {
        const char *path = test_path(exr_craft_name(cases[k]));
        CHECK(exr_craft_write(path, cases[k]) == 0);
        image img;
        REQUIRE_OK(ctx, image_read(ctx, path, &img));
        CHECK(img.width == EXR_CRAFT_WIDTH && img.height == EXR_CRAFT_HEIGHT && img.channels == 3);
        int bad = 0;
        for (int y = 0; y < EXR_CRAFT_HEIGHT; y++)
            for (int x = 0; x < EXR_CRAFT_WIDTH; x++)
                for (int c = 0; c < 3; c++)
                    bad += img.data[(y * EXR_CRAFT_WIDTH + x) * 3 + c] != exr_craft_value(x, y, c);
        CHECK_MSG(bad == 0, "%s: %d samples differ", path, bad);
        image_free(&img);
    }
    pbdr_context_release(ctx);
}

/* Each corruption OpenEXR fixed after 3.1.5 is refused by pbdr's own
 * check, with a message naming the file and the chunk. */
TEST(exr_read_refuses_short_chunks)
{
    pbdr_context *ctx = test_context(1);
    static const struct {
        exr_craft_case c;
        const char *says;
    } cases[] = {
        {EXR_CRAFT_NONE_SHORT, "chunk 0 is stored uncompressed but holds 48 bytes, not the 96"},
        {EXR_CRAFT_ZIP_SHORT, "chunk 0 inflates to 768 bytes, not the 1536"},
        {EXR_CRAFT_ZIPS_SHORT, "chunk 0 inflates to 48 bytes, not the 96"},
        {EXR_CRAFT_PXR24_SHORT, "chunk 0 inflates to 1080 bytes, not the 1152"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        const char *path = test_path(exr_craft_name(cases[k].c));
        CHECK(exr_craft_write(path, cases[k].c) == 0);
        image img;
        memset(&img, 0, sizeof img);
        pbdr_status st = image_read(ctx, path, &img);
        const char *msg = pbdr_last_error(ctx);
        CHECK_MSG(st == PBDR_ERROR_PARSE, "%s: read with status %s", path, pbdr_status_string(st));
        CHECK_MSG(strstr(msg, path) && strstr(msg, cases[k].says), "%s: message '%s' lacks '%s'", path, msg,
                  cases[k].says);
        CHECK(img.data == NULL);
        printf("    %s\n", msg);
    }
    pbdr_context_release(ctx);
}
