/* JPEG, BMP, TGA, Radiance HDR and PFM/PPM images through OpenImageIO (see
 * image_oiio.h).
 *
 * Why OpenImageIO: real Mitsuba scenes use these formats for textures and
 * environment maps (JPEG in most of Mitsuba's own test scenes, BMP, TGA,
 * Radiance HDR), and reading files from the wild calls for decoders that
 * are maintained, fuzzed and used on untrusted input by others, not
 * hand-written ones. OpenImageIO (Debian's libopenimageio-dev) reads all of
 * them behind one API: JPEG through libjpeg-turbo, the rest with its own
 * readers, and it reports truncated and corrupt files as errors instead of
 * filling in pixels. It is C++, so it lives behind this one unit with a C
 * interface, as OpenVDB does in media/vdb_io.cpp; no exception crosses it.
 * The unit is a module that core/image.c loads when it first meets such a
 * file (image_oiio.h says why: OpenImageIO's start-up cost).
 * EXR stays with pbdr's own reader (core/image.c, which checks chunks
 * before OpenEXR decodes them) and PNG with libpng.
 *
 * Semantics follow Mitsuba 3's Bitmap (src/core/bitmap.cpp): 8- and 16-bit
 * integer images are sRGB-encoded (the texture decodes them unless `raw`),
 * floating-point ones (HDR, PFM) linear; gray, gray + alpha, RGB and RGBA
 * stay as stored. OpenImageIO expands a BMP palette to the colours it
 * holds (Mitsuba reads 8-bit BMP indices as gray levels; the two agree for
 * gray palettes). */
#include <stdint.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <exception>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include <OpenImageIO/imageio.h>

#include "core/image_oiio.h"

namespace {

/* The first line of an OpenImageIO message (they can span several). */
std::string first_line(std::string msg)
{
    size_t nl = msg.find('\n');
    if (nl != std::string::npos)
        msg.resize(nl);
    return msg.empty() ? std::string("unknown error") : msg;
}

const char *format_title(const std::string &format)
{
    if (format == "jpeg")
        return "JPEG";
    if (format == "bmp")
        return "BMP";
    if (format == "targa")
        return "TGA";
    if (format == "hdr")
        return "Radiance HDR";
    return "PFM/PPM";
}

pbdr_status fail(image_oiio_result *r, pbdr_status st, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
pbdr_status fail(image_oiio_result *r, pbdr_status st, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->message, sizeof r->message, fmt, ap);
    va_end(ap);
    return r->status = st;
}

pbdr_status read_oiio(const image_oiio_request *rq, image_oiio_result *r)
{
    const std::string format = rq->format;
    const char *title = format_title(format);
    struct stat st;
    if (stat(rq->path, &st) != 0)
        return fail(r, PBDR_ERROR_IO, "cannot open file");
    OIIO::ImageSpec config;
    config.attribute("oiio:UnassociatedAlpha", 1); /* colour as stored, as Mitsuba keeps it */
    std::unique_ptr<OIIO::ImageInput> in = OIIO::ImageInput::create(format, false, &config);
    if (!in)
        return fail(r, PBDR_ERROR_UNSUPPORTED, "this OpenImageIO has no %s reader (%s)", title,
                    first_line(OIIO::geterror()).c_str());
    in->threads(1); /* the caller's threads are busy elsewhere; one image at a time */
    OIIO::ImageSpec spec;
    if (!in->open(rq->path, spec, config))
        return fail(r, PBDR_ERROR_PARSE, "corrupt or unreadable %s file (OpenImageIO: %s)", title,
                    first_line(in->geterror()).c_str());
    if (spec.width < 1 || spec.height < 1 || spec.depth != 1)
        return fail(r, PBDR_ERROR_PARSE, "%s image of %dx%dx%d pixels is invalid", title, spec.width, spec.height,
                    spec.depth);
    if (spec.nchannels < 1 || spec.nchannels > 4)
        return fail(r, PBDR_ERROR_UNSUPPORTED, "%s image with %d channels (1 to 4 are read)", title, spec.nchannels);
    if (spec.width > rq->max_side || spec.height > rq->max_side ||
        (size_t)spec.width * (size_t)spec.height > rq->max_pixels)
        return fail(r, PBDR_ERROR_LIMIT, "image size %dx%d exceeds the limit (%d per side, %zu pixels)", spec.width,
                    spec.height, rq->max_side, rq->max_pixels);
    if ((double)spec.width * (double)spec.height > (double)st.st_size * rq->max_pixels_per_byte)
        return fail(r, PBDR_ERROR_LIMIT, "the header announces %dx%d pixels, more than a file of %lld bytes can "
                    "hold (truncated or corrupt)", spec.width, spec.height, (long long)st.st_size);

    /* Integer data is read as stored and scaled here exactly as pbdr's PNG
     * reader scales it (v / 255, v / 65535); floating point as floats. */
    const OIIO::TypeDesc stored = spec.format;
    const bool is8 = stored == OIIO::TypeDesc::UINT8, is16 = stored == OIIO::TypeDesc::UINT16;
    const bool is_float = stored.basetype == OIIO::TypeDesc::FLOAT || stored.basetype == OIIO::TypeDesc::HALF ||
                          stored.basetype == OIIO::TypeDesc::DOUBLE;
    if (!is8 && !is16 && !is_float)
        return fail(r, PBDR_ERROR_UNSUPPORTED, "%s image of %s samples (8- and 16-bit unsigned integer or floating "
                    "point are read)", title, stored.c_str());
    /* OpenImageIO rescales a PPM/PGM's samples from its maxval to the full
     * range, and 2.4 rounds 16-bit ones down by one about half the time
     * (0xc8c9 reads as 0xc8c8); Mitsuba takes them as stored. Only maxval
     * 255 means the same in both. */
    const OIIO::ParamValue *bits = spec.find_attribute("oiio:BitsPerSample");
    if (format == "pnm" && !is_float && (!is8 || (bits && bits->get_float() != 8.0f)))
        return fail(r, PBDR_ERROR_UNSUPPORTED, "a PPM/PGM file with samples of %g bits (maxval other than 255) is not "
                    "read: OpenImageIO rescales and rounds them where Mitsuba takes them as stored",
                    bits ? (double)bits->get_float() : 16.0);
    const size_t count = (size_t)spec.width * (size_t)spec.height * (size_t)spec.nchannels;
    r->data = (float *)malloc(count * sizeof(float));
    if (!r->data)
        return fail(r, PBDR_ERROR_OUT_OF_MEMORY, "out of memory for a %dx%d image", spec.width, spec.height);
    bool ok;
    if (is8) {
        std::vector<uint8_t> v(count);
        ok = in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::UINT8, v.data());
        for (size_t i = 0; ok && i < count; i++)
            r->data[i] = (float)v[i] / 255.0f;
    } else if (is16) {
        std::vector<uint16_t> v(count);
        ok = in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::UINT16, v.data());
        for (size_t i = 0; ok && i < count; i++)
            r->data[i] = (float)v[i] / 65535.0f;
    } else {
        ok = in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, r->data);
    }
    /* A reader that recovers from damage (libjpeg fills the rest of a
     * truncated JPEG with gray) says so through its error state, even when
     * it returns true. */
    const std::string err = in->geterror();
    if (!ok || !err.empty())
        return fail(r, PBDR_ERROR_PARSE, "corrupt or truncated %s file (OpenImageIO: %s)", title,
                    first_line(err).c_str());
    in->close();
    r->width = spec.width;
    r->height = spec.height;
    r->channels = spec.nchannels;
    r->integer_samples = !is_float;
    return r->status = PBDR_OK;
}

} // namespace

extern "C" void pbdr_image_oiio_read(const image_oiio_request *request, image_oiio_result *result)
{
    memset(result, 0, sizeof *result);
    if (!request || request->abi != IMAGE_OIIO_ABI) {
        fail(result, PBDR_ERROR_INTERNAL, "the image module was built for another pbdr (interface %d, not %d)",
             IMAGE_OIIO_ABI, request ? request->abi : -1);
        return;
    }
    try {
        read_oiio(request, result);
    } catch (const std::bad_alloc &) {
        fail(result, PBDR_ERROR_OUT_OF_MEMORY, "out of memory");
    } catch (const std::exception &e) {
        fail(result, PBDR_ERROR_PARSE, "%s", e.what());
    } catch (...) {
        fail(result, PBDR_ERROR_INTERNAL, "unknown C++ exception");
    }
    if (result->status != PBDR_OK) {
        free(result->data);
        result->data = NULL;
    }
}
