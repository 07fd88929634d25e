/* Spectra -> linear sRGB as Mitsuba 3's RGB variants convert them (see spectrum.h).
 *
 * The integral follows Mitsuba's spectrum_list_to_srgb: 1000 wavelengths
 * spread evenly over [360, 830] nm (end points included), each weighted by
 * the colour matching functions (and by D65 for non-emitted quantities),
 * summed, scaled by (830 - 360) / 1000 and by 1 / 106.75..., the integral of
 * y-bar that makes a unit spectrum's luminance 1. The tables are the CIE's
 * published data stored as floats, as Mitsuba stores them, so that the
 * conversion gives Mitsuba's numbers to float precision. */
#include "spectrum.h"

#include <math.h>
#include <stdlib.h>

#define SPECTRUM_TABLE_SIZE 95 /* 360, 365, ..., 830 nm */

/* CIE 1931 standard colorimetric observer (2 degrees), 5 nm steps from 360 to
 * 830 nm (CIE 015:2004, table T.4): x-bar, y-bar, z-bar. */
static const float cie_x[SPECTRUM_TABLE_SIZE] = {
    0.0001299, 0.0002321, 0.0004149, 0.0007416, 0.001368, 0.002236, 0.004243, 0.00765, 0.01431, 0.02319, 0.04351,
    0.07763, 0.13438, 0.21477, 0.2839, 0.3285, 0.34828, 0.34806, 0.3362, 0.3187, 0.2908, 0.2511, 0.19536, 0.1421,
    0.09564, 0.05795001, 0.03201, 0.0147, 0.0049, 0.0024, 0.0093, 0.0291, 0.06327, 0.1096, 0.1655, 0.2257499, 0.2904,
    0.3597, 0.4334499, 0.5120501, 0.5945, 0.6784, 0.7621, 0.8425, 0.9163, 0.9786, 1.0263, 1.0567, 1.0622, 1.0456,
    1.0026, 0.9384, 0.8544499, 0.7514, 0.6424, 0.5419, 0.4479, 0.3608, 0.2835, 0.2187, 0.1649, 0.1212, 0.0874, 0.0636,
    0.04677, 0.0329, 0.0227, 0.01584, 0.01135916, 0.008110916, 0.005790346, 0.004109457, 0.002899327, 0.00204919,
    0.001439971, 0.0009999493, 0.0006900786, 0.0004760213, 0.0003323011, 0.0002348261, 0.0001661505, 0.000117413,
    8.307527e-05, 5.870652e-05, 4.150994e-05, 2.935326e-05, 2.067383e-05, 1.455977e-05, 1.025398e-05, 7.221456e-06,
    5.085868e-06, 3.581652e-06, 2.522525e-06, 1.776509e-06, 1.251141e-06,
};
static const float cie_y[SPECTRUM_TABLE_SIZE] = {
    3.917e-06, 6.965e-06, 1.239e-05, 2.202e-05, 3.9e-05, 6.4e-05, 0.00012, 0.000217, 0.000396, 0.00064, 0.00121,
    0.00218, 0.004, 0.0073, 0.0116, 0.01684, 0.023, 0.0298, 0.038, 0.048, 0.06, 0.0739, 0.09098, 0.1126, 0.13902,
    0.1693, 0.20802, 0.2586, 0.323, 0.4073, 0.503, 0.6082, 0.71, 0.7932, 0.862, 0.9148501, 0.954, 0.9803, 0.9949501,
    1, 0.995, 0.9786, 0.952, 0.9154, 0.87, 0.8163, 0.757, 0.6949, 0.631, 0.5668, 0.503, 0.4412, 0.381, 0.321, 0.265,
    0.217, 0.175, 0.1382, 0.107, 0.0816, 0.061, 0.04458, 0.032, 0.0232, 0.017, 0.01192, 0.00821, 0.005723, 0.004102,
    0.002929, 0.002091, 0.001484, 0.001047, 0.00074, 0.00052, 0.0003611, 0.0002492, 0.0001719, 0.00012, 8.48e-05,
    6e-05, 4.24e-05, 3e-05, 2.12e-05, 1.499e-05, 1.06e-05, 7.4657e-06, 5.2578e-06, 3.7029e-06, 2.6078e-06, 1.8366e-06,
    1.2934e-06, 9.1093e-07, 6.4153e-07, 4.5181e-07,
};
static const float cie_z[SPECTRUM_TABLE_SIZE] = {
    0.0006061, 0.001086, 0.001946, 0.003486, 0.006450001, 0.01054999, 0.02005001, 0.03621, 0.06785001, 0.1102, 0.2074,
    0.3713, 0.6456, 1.0390501, 1.3856, 1.62296, 1.74706, 1.7826, 1.77211, 1.7441, 1.6692, 1.5281, 1.28764, 1.0419,
    0.8129501, 0.6162, 0.46518, 0.3533, 0.272, 0.2123, 0.1582, 0.1117, 0.07824999, 0.05725001, 0.04216, 0.02984,
    0.0203, 0.0134, 0.008749999, 0.005749999, 0.0039, 0.002749999, 0.0021, 0.0018, 0.001650001, 0.0014, 0.0011, 0.001,
    0.0008, 0.0006, 0.00034, 0.00024, 0.00019, 0.0001, 4.999999e-05, 3e-05, 2e-05, 1e-05, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
};
/* CIE standard illuminant D65, relative spectral power (100 at 560 nm), 5 nm steps from 360 to 830 nm
 * (CIE 015:2004, table T.1). */
static const float d65_relative[SPECTRUM_TABLE_SIZE] = {
    46.6383, 49.3637, 52.0891, 51.0323, 49.9755, 52.3118, 54.6482, 68.7015, 82.7549, 87.1204, 91.486, 92.4589,
    93.4318, 90.057, 86.6823, 95.7736, 104.865, 110.936, 117.008, 117.41, 117.812, 116.336, 114.861, 115.392, 115.923,
    112.367, 108.811, 109.082, 109.354, 108.578, 107.802, 106.296, 104.79, 106.239, 107.689, 106.047, 104.405,
    104.225, 104.046, 102.023, 100, 98.1671, 96.3342, 96.0611, 95.788, 92.2368, 88.6856, 89.3459, 90.0062, 89.8026,
    89.5991, 88.6489, 87.6987, 85.4936, 83.2886, 83.4939, 83.6992, 81.863, 80.0268, 80.1207, 80.2146, 81.2462,
    82.2778, 80.281, 78.2842, 74.0027, 69.7213, 70.6652, 71.6091, 72.979, 74.349, 67.9765, 61.604, 65.7448, 69.8856,
    72.4863, 75.087, 69.3398, 63.5927, 55.0054, 46.4182, 56.6118, 66.8054, 65.0941, 63.3828, 63.8434, 64.304, 61.8779,
    59.4519, 55.7054, 51.959, 54.6998, 57.4406, 58.8765, 60.3125,
};

/* The luminance of a unit spectrum under Mitsuba's integral of y-bar, and the
 * integral of D65 * y-bar, each made 1 by these factors (Mitsuba's
 * MI_CIE_Y_NORMALIZATION and MI_CIE_D65_NORMALIZATION). */
static const double cie_y_normalization = 1.0 / 106.7502593994140625;
static const double d65_normalization = 1.0 / 98.99741751876255;

/* XYZ -> linear Rec. 709 (sRGB) primaries, D65 white; the coefficients are
 * single precision in Mitsuba, and so they are here. */
static const float xyz_to_srgb_matrix[9] = {
    3.240479f, -1.537150f, -0.498535f,
    -0.969256f, 1.875991f,  0.041556f,
    0.055648f, -0.204043f, 1.057311f,
};

/* Linear interpolation of a 5 nm table; 0 outside [360, 830]. */
static double table_lookup(const float *table, double lambda)
{
    if (!(lambda >= SPECTRUM_LAMBDA_MIN && lambda <= SPECTRUM_LAMBDA_MAX))
        return 0.0;
    const double per_nm = (SPECTRUM_TABLE_SIZE - 1) / (SPECTRUM_LAMBDA_MAX - SPECTRUM_LAMBDA_MIN);
    double t = (lambda - SPECTRUM_LAMBDA_MIN) * per_nm;
    int i = (int)t;
    if (i > SPECTRUM_TABLE_SIZE - 2)
        i = SPECTRUM_TABLE_SIZE - 2;
    double w1 = t - i;
    return (1.0 - w1) * table[i] + w1 * table[i + 1];
}

void spectrum_cie1931(double lambda, double xyz[3])
{
    xyz[0] = table_lookup(cie_x, lambda);
    xyz[1] = table_lookup(cie_y, lambda);
    xyz[2] = table_lookup(cie_z, lambda);
}

double spectrum_d65(double lambda)
{
    return table_lookup(d65_relative, lambda) * d65_normalization;
}

double spectrum_blackbody(double lambda, double temperature)
{
    /* CODATA 2014 constants, as in Mitsuba's blackbody plugin */
    const double c = 2.99792458e8, h = 6.62607004e-34, k = 1.38064852e-23;
    double l = lambda * 1e-9; /* m */
    double l5 = l * l * l * l * l;
    /* 2 h c^2 / (l^5 (exp(h c / (l k T)) - 1)) is per metre of wavelength; 1e-9 makes it per nm */
    return 1e-9 * 2.0 * h * c * c / (l5 * expm1(h * c / (l * k * temperature)));
}

void spectrum_xyz_to_srgb(const double xyz[3], double rgb[3])
{
    for (int i = 0; i < 3; i++)
        rgb[i] = (double)xyz_to_srgb_matrix[3 * i] * xyz[0] + (double)xyz_to_srgb_matrix[3 * i + 1] * xyz[1] +
                 (double)xyz_to_srgb_matrix[3 * i + 2] * xyz[2];
}

/* The value of a SAMPLED or BLACKBODY spectrum at lambda; 0 when lambda lies
 * outside the spectrum's support (where Mitsuba's integral skips it). */
static int spectrum_at(const spectrum *s, double lambda, double *value)
{
    if (s->kind == SPECTRUM_BLACKBODY) {
        if (lambda < s->range[0] || lambda > s->range[1])
            return 0;
        *value = spectrum_blackbody(lambda, s->temperature);
        return 1;
    }
    size_t n = s->count;
    if (lambda < s->wavelengths[0] || lambda > s->wavelengths[n - 1])
        return 0;
    /* the last sample at or below lambda, at most n - 2 (binary search) */
    size_t lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        if (s->wavelengths[mid] <= lambda)
            lo = mid;
        else
            hi = mid;
    }
    double w0 = s->wavelengths[lo], w1 = s->wavelengths[lo + 1];
    *value = ((lambda - w1) * s->values[lo] + (w0 - lambda) * s->values[lo + 1]) / (w0 - w1);
    return 1;
}

void spectrum_to_srgb(const spectrum *s, spectrum_use use, double rgb[3])
{
    if (s->kind == SPECTRUM_UNIFORM) {
        if (use == SPECTRUM_EMISSION) {
            /* a flat emission spectrum has XYZ (v, v, v): not white in sRGB, whose white is D65 */
            double xyz[3] = {s->value, s->value, s->value};
            spectrum_xyz_to_srgb(xyz, rgb);
        } else {
            rgb[0] = rgb[1] = rgb[2] = s->value;
        }
        return;
    }
    const int steps = 1000;
    double xyz[3] = {0, 0, 0};
    for (int i = 0; i < steps; i++) {
        double lambda = SPECTRUM_LAMBDA_MIN + (i / (double)(steps - 1)) * (SPECTRUM_LAMBDA_MAX - SPECTRUM_LAMBDA_MIN);
        double v, cmf[3];
        if (!spectrum_at(s, lambda, &v))
            continue;
        spectrum_cie1931(lambda, cmf);
        double weight = v * (use == SPECTRUM_EMISSION ? 1.0 : spectrum_d65(lambda));
        for (int k = 0; k < 3; k++)
            xyz[k] += cmf[k] * weight;
    }
    for (int k = 0; k < 3; k++)
        xyz[k] *= (SPECTRUM_LAMBDA_MAX - SPECTRUM_LAMBDA_MIN) * cie_y_normalization / steps;
    spectrum_xyz_to_srgb(xyz, rgb);
    /* out-of-gamut colours are clamped as Mitsuba clamps them */
    for (int k = 0; k < 3; k++) {
        if (rgb[k] < 0.0)
            rgb[k] = 0.0;
        if (use == SPECTRUM_REFLECTANCE && rgb[k] > 1.0)
            rgb[k] = 1.0;
    }
}

void spectrum_free(spectrum *s)
{
    free(s->wavelengths);
    free(s->values);
    s->wavelengths = s->values = NULL;
    s->count = 0;
}
