/* Spectra as scene files give them, and their linear sRGB (Rec. 709 primaries,
 * D65 white) values as Mitsuba 3's RGB variants compute them.
 *
 * pbdr renders in RGB. A spectrum written in a scene (a uniform value, a
 * piecewise-linear wavelength:value list, a black body) is converted once,
 * when the scene is loaded, the way Mitsuba's RGB variants convert it
 * (Properties::get_texture_impl and spectrum_list_to_srgb of Mitsuba 3):
 * integrated against the CIE 1931 2-degree colour matching functions, turned
 * into XYZ and then into linear sRGB. How depends on what the colour is:
 *  - a reflectance (a BSDF's albedo) is weighted by the D65 illuminant, so a
 *    constant spectrum v comes out as the gray (v, v, v), and the result is
 *    clamped to [0, 1];
 *  - an unbounded non-emitted quantity (a conductor's eta and k, a medium's
 *    coefficients) is weighted by D65 too, and only clamped at 0;
 *  - emitted light (radiance, intensity, irradiance) is not weighted: a
 *    uniform spectrum v is the XYZ colour (v, v, v), which in sRGB is
 *    v * (1.2048, 0.9483, 0.9089), a light purple, exactly as in Mitsuba's
 *    RGB and spectral variants.
 * Black bodies follow Planck's law in W m^-2 sr^-1 nm^-1 (Mitsuba's units).
 * Mitsuba's RGB variants cannot evaluate a black body at all (they stop with
 * "not implemented"); pbdr gives the colour its spectral variants render for
 * it, which is the same integral as for a wavelength list. */
#ifndef PBDR_CORE_SPECTRUM_H
#define PBDR_CORE_SPECTRUM_H

#include <stddef.h>

/* The wavelength range of the colour matching functions (nm). */
#define SPECTRUM_LAMBDA_MIN 360.0
#define SPECTRUM_LAMBDA_MAX 830.0

typedef enum spectrum_use {
    SPECTRUM_REFLECTANCE, /* weighted by D65, clamped to [0, 1] (Mitsuba's get_texture) */
    SPECTRUM_UNBOUNDED,   /* weighted by D65, clamped at 0 (get_unbounded_texture: eta, k, media) */
    SPECTRUM_EMISSION     /* not weighted, clamped at 0 (get_emissive_texture: emitters) */
} spectrum_use;

typedef enum spectrum_kind {
    SPECTRUM_UNIFORM,   /* the same value at every wavelength */
    SPECTRUM_SAMPLED,   /* piecewise linear between (wavelength, value) samples, zero outside them */
    SPECTRUM_BLACKBODY  /* Planck's law at a temperature, zero outside a wavelength range */
} spectrum_kind;

typedef struct spectrum {
    spectrum_kind kind;
    double value;         /* UNIFORM */
    size_t count;         /* SAMPLED: >= 2 samples, wavelengths strictly increasing (nm) */
    double *wavelengths;  /* SAMPLED (owned by whoever owns the spectrum; spectrum_free) */
    double *values;       /* SAMPLED */
    double temperature;   /* BLACKBODY: kelvin, > 0 */
    double range[2];      /* BLACKBODY: wavelengths (nm) where it emits; Mitsuba's default is [360, 830] */
} spectrum;

/* Frees a SAMPLED spectrum's arrays (and clears them). */
void spectrum_free(spectrum *s);

/* The linear sRGB colour of s used as `use`. A black body is only light:
 * the caller must not ask for it as a reflectance or unbounded quantity. */
void spectrum_to_srgb(const spectrum *s, spectrum_use use, double rgb[3]);

/* The CIE 1931 2-degree colour matching functions at lambda nm (linear
 * interpolation of the 5 nm table; zero outside [360, 830]). */
void spectrum_cie1931(double lambda, double xyz[3]);

/* The CIE D65 illuminant at lambda nm, scaled as Mitsuba scales it (its
 * relative power at 560 nm, 100, divided by 98.997...). */
double spectrum_d65(double lambda);

/* Black-body spectral radiance (Planck's law) at lambda nm and temperature
 * kelvin, in W m^-2 sr^-1 nm^-1. */
double spectrum_blackbody(double lambda, double temperature);

/* XYZ -> linear sRGB with the matrix Mitsuba uses (Rec. 709 primaries, D65). */
void spectrum_xyz_to_srgb(const double xyz[3], double rgb[3]);

#endif
