/* Texture and environment-map formats other than EXR and PNG (JPEG, BMP,
 * TGA, Radiance HDR, PFM/PPM), read through OpenImageIO by the module
 * core/image_oiio.cpp. core/image.c loads that module (dlopen) the first
 * time such a file is read: OpenImageIO links about 240 shared libraries
 * (OpenCV, FFmpeg, GDAL, DCMTK, ...), and linking it into libpbdr made
 * every pbdr process start 1.0 s slower and 100 MB larger, scenes without
 * such files included. This is the module's interface: plain C, no calls
 * back into libpbdr, so it works the same beside the shared and the static
 * library. */
#ifndef PBDR_CORE_IMAGE_OIIO_H
#define PBDR_CORE_IMAGE_OIIO_H

#include <stddef.h>

#include "pbdr.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Changed whenever the structs below change; the module refuses others. */
#define IMAGE_OIIO_ABI 1

/* The module's file name and its entry point. */
#define IMAGE_OIIO_MODULE "pbdr-image-oiio.so"
#define IMAGE_OIIO_ENTRY "pbdr_image_oiio_read"

typedef struct image_oiio_request {
    int abi;                    /* IMAGE_OIIO_ABI */
    const char *path;
    const char *format;         /* OpenImageIO's reader: "jpeg", "bmp", "targa", "hdr", "pnm" */
    int max_side;               /* refused before allocating: a larger width or height, */
    size_t max_pixels;          /* more pixels, */
    double max_pixels_per_byte; /* or more pixels per byte of file than any coding packs */
} image_oiio_request;

typedef struct image_oiio_result {
    pbdr_status status;
    int width, height, channels; /* channels 1..4 as stored: Y, YA, RGB, RGBA (alpha not premultiplied) */
    int integer_samples;         /* 8- or 16-bit integer data (scaled to [0, 1]): sRGB-encoded */
    float *data;                 /* malloc'ed, row-major, top row first, interleaved; caller frees */
    char message[512];           /* why it failed, without the path */
} image_oiio_result;

typedef void (*image_oiio_read_fn)(const image_oiio_request *request, image_oiio_result *result);

/* The entry point (IMAGE_OIIO_ENTRY). */
void pbdr_image_oiio_read(const image_oiio_request *request, image_oiio_result *result);

#ifdef __cplusplus
}
#endif
#endif
