/* Float images and their file formats: OpenEXR (core C API) and PNG (libpng)
 * both ways; JPEG, BMP, TGA, Radiance HDR, PFM and PPM read through
 * OpenImageIO (core/image_oiio.h). */
#ifndef PBDR_CORE_IMAGE_H
#define PBDR_CORE_IMAGE_H

#include <stddef.h>

#include "context.h"

/* Largest width or height accepted from any file or caller, and the largest
 * pixel count; checked before allocation. */
#define IMAGE_MAX_SIDE 65536
#define IMAGE_MAX_PIXELS ((size_t)1 << 28)

typedef struct image {
    int width, height, channels; /* channels 1..4: Y, YA, RGB, RGBA */
    float *data;                 /* row-major, top row first, interleaved */
    int srgb_encoded;            /* 1 when data holds sRGB-encoded values in [0,1]
                                    (8/16-bit PNG as read), 0 when linear (EXR) */
} image;

/* Allocates a zeroed image. */
pbdr_status image_alloc(pbdr_context *ctx, image *img, int width, int height, int channels);
void image_free(image *img);

/* Reads .exr (scanline or tiled, half/float/uint channels; R,G,B[,A] or Y
 * channel sets; the data window; every chunk checked before OpenEXR decodes
 * it), .png (gray, gray+alpha, RGB, RGBA, palette, 8 or 16 bits), or JPEG,
 * BMP, TGA, Radiance HDR, PFM and PPM (maxval 255) through OpenImageIO,
 * chosen by content, not name (TGA 1.0, which has no signature, by the
 * extension .tga). As Mitsuba's Bitmap: EXR, HDR and PFM data is linear;
 * 8- and 16-bit integer data is returned as stored, scaled to [0,1], with
 * srgb_encoded = 1. Errors name the file. */
pbdr_status image_read(pbdr_context *ctx, const char *path, image *out);

/* Policy for images used as scene data or targets (textures, environment
 * maps, gradient targets): every pixel must be finite. image_read itself
 * returns what the file holds (EXR stores Inf and NaN faithfully); its
 * consumers call this, which fails with PBDR_ERROR_NUMERIC naming path and
 * the first bad pixel. */
pbdr_status image_check_finite(pbdr_context *ctx, const char *path, const image *img);

/* Writes .exr (float32, channels R,G,B[,A] or Y, ZIP compression done by
 * pbdr, a chunk stored raw when zlib does not shrink it) or .png (8-bit,
 * linear values sRGB-encoded and clamped, or written as they are when
 * img->srgb_encoded) chosen by the extension of path; through atomic_file,
 * which reads the file back (bytes, then every pixel decoded again and
 * compared bit for bit) before it renames it into place, so a failure
 * leaves nothing behind and a file that does not read back as meant is an
 * error naming it. */
pbdr_status image_write(pbdr_context *ctx, const char *path, const image *img);

/* Moves img's pixels into a public image handle (replacing what it held);
 * img is left empty. */
typedef struct pbdr_image pbdr_image;
void image_wrap_into(pbdr_image *dst, image *img);

/* The core image inside a public handle. */
const image *image_of(const pbdr_image *img);

/* sRGB transfer functions (IEC 61966-2-1). */
float srgb_to_linear(float v);
float linear_to_srgb(float v);

#endif
