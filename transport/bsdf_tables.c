/* Mitsuba's named material tables: dielectric IORs and conductor complex IORs. */
#include <string.h>
#include <strings.h>

#include "bsdf.h"

/* ------------------------------------------------------------ named tables */

/* Mitsuba 3's named IORs (include/mitsuba/render/ior.h; mostly Hecht, Optics,
 * 4th ed., 0-20 C at ~589 nm). Names are matched case-insensitively, as
 * Mitsuba lower-cases them. */
static const struct { const char *name; float ior; } ior_table[] = {
    {"vacuum", 1.0f},
    {"helium", 1.000036f},
    {"hydrogen", 1.000132f},
    {"air", 1.000277f},
    {"carbon dioxide", 1.00045f},
    {"water", 1.3330f},
    {"acetone", 1.36f},
    {"ethanol", 1.361f},
    {"carbon tetrachloride", 1.461f},
    {"glycerol", 1.4729f},
    {"benzene", 1.501f},
    {"silicone oil", 1.52045f},
    {"bromine", 1.661f},
    {"water ice", 1.31f},
    {"fused quartz", 1.458f},
    {"pyrex", 1.470f},
    {"acrylic glass", 1.49f},
    {"polypropylene", 1.49f},
    {"bk7", 1.5046f},
    {"sodium chloride", 1.544f},
    {"amber", 1.55f},
    {"pet", 1.5750f},
    {"diamond", 2.419f},
};

int bsdf_lookup_ior(const char *name, float *ior)
{
    for (size_t i = 0; i < sizeof ior_table / sizeof ior_table[0]; i++)
        if (strcasecmp(name, ior_table[i].name) == 0) {
            *ior = ior_table[i].ior;
            return 1;
        }
    return 0;
}

/* RGB complex IORs of Mitsuba's conductor presets. Mitsuba (like PBRT) ships
 * the Luxpop/Palik spectra (data/ior/<name>.{eta,k}.spd); these linear-sRGB
 * triples are those spectra integrated against the sRGB colour matching
 * functions, as tabulated by the Tungsten renderer (ComplexIorData.hpp) and
 * reused by Nori and other RGB renderers -- not point samples at one
 * wavelength per channel. Mitsuba's RGB mode does its own spectral-to-RGB
 * conversion and its spectral modes never reduce to three numbers, so
 * renders agree closely but not exactly. Mitsuba's "_palik" variants are
 * alternative measurements of the same materials; they map to the same
 * triple here. "none" is Mitsuba's default: eta 0, k 1, a perfect mirror. */
enum { CONDUCTOR_PLAIN = 1, CONDUCTOR_PALIK = 2 }; /* which of "X" and "X_palik" Mitsuba offers */
static const struct { const char *name; int variants; vec3 eta, k; } conductor_table[] = {
    {"none", CONDUCTOR_PLAIN, {0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}},
    {"a-C", CONDUCTOR_PLAIN, {2.9440999183f, 2.2271502925f, 1.9681668794f}, {0.8874329109f, 0.7993216383f, 0.8152862927f}},
    {"Ag", CONDUCTOR_PLAIN, {0.1552646489f, 0.1167232965f, 0.1383806959f}, {4.8283433224f, 3.1222459278f, 2.1469504455f}},
    {"Al", CONDUCTOR_PLAIN, {1.6574599595f, 0.8803689579f, 0.5212287346f}, {9.2238691996f, 6.2695232477f, 4.8370012281f}},
    {"AlAs", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.6051023902f, 3.2329365777f, 2.2175611545f}, {0.0006670247f, -0.0004999400f, 0.0074261204f}},
    {"AlSb", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {-0.0485225705f, 4.1427547893f, 4.6697691348f}, {-0.0363741915f, 0.0937665154f, 1.3007390124f}},
    {"Au", CONDUCTOR_PLAIN, {0.1431189557f, 0.3749570432f, 1.4424785571f}, {3.9831604247f, 2.3857207478f, 1.6032152899f}},
    {"Be", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.1850592788f, 3.1850604423f, 2.7840913457f}, {3.8354398268f, 3.0101260162f, 2.8690088743f}},
    {"Cr", CONDUCTOR_PLAIN, {4.3696828663f, 2.9167024892f, 1.6547005413f}, {5.2064337956f, 4.2313645277f, 3.7549467933f}},
    {"CsI", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.1449030413f, 1.7023164587f, 1.6624194173f}, {0.f, 0.f, 0.f}},
    {"Cu", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.2004376970f, 0.9240334304f, 1.1022119527f}, {3.9129485033f, 2.4528477015f, 2.1421879552f}},
    {"Cu2O", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.5492833755f, 2.9520622449f, 2.7369202137f}, {0.1132179294f, 0.1946659670f, 0.6001681264f}},
    {"CuO", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.2453822204f, 2.4496293965f, 2.1974114493f}, {0.5202739621f, 0.5707372756f, 0.7172250613f}},
    {"d-C", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.7112524747f, 2.3185812849f, 2.2288565009f}, {0.f, 0.f, 0.f}},
    {"Hg", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.3989314904f, 1.4400254917f, 0.9095512090f}, {6.3276269444f, 4.3719414152f, 3.4217899270f}},
    {"HgTe", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.7795267752f, 3.2309984581f, 2.6600252401f}, {1.6319827058f, 1.5808189339f, 1.7295753852f}},
    {"Ir", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.0864098394f, 2.0821938440f, 1.6178866805f}, {5.5921510077f, 4.0671757150f, 3.2672611269f}},
    {"K", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.0640493070f, 0.0464100621f, 0.0381842017f}, {2.1042155920f, 1.3489364357f, 0.9132113889f}},
    {"Li", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {0.2657871942f, 0.1956102432f, 0.2209198538f}, {3.5401743407f, 2.3111306542f, 1.6685930000f}},
    {"MgO", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.0895885542f, 1.6507224525f, 1.5948759692f}, {0.f, 0.f, 0.f}},
    {"Mo", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.4837010280f, 3.5254578255f, 2.7760769438f}, {4.1111307988f, 3.4208716252f, 3.1506031404f}},
    {"Na", CONDUCTOR_PALIK, {0.0602665320f, 0.0561412435f, 0.0619909494f}, {3.1792906496f, 2.1124800781f, 1.5790940266f}},
    {"Nb", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.4201353595f, 2.7901921379f, 2.3955856658f}, {3.4413817900f, 2.7376437930f, 2.5799132708f}},
    {"Ni", CONDUCTOR_PALIK, {2.3672753521f, 1.6633583302f, 1.4670554172f}, {4.4988329911f, 3.0501643957f, 2.3454274399f}},
    {"Rh", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.5857954933f, 1.8601866068f, 1.5544279524f}, {6.7822927110f, 4.7029501026f, 3.9760892461f}},
    {"Se", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.0592611085f, 2.8426947380f, 2.8207582835f}, {0.7543791750f, 0.6385150558f, 0.5215872029f}},
    {"SiC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.1723450205f, 2.5259677964f, 2.4793623897f}, {0.0000007284f, -0.0000006859f, 0.0000100150f}},
    {"SnTe", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {4.5251865890f, 1.9811525984f, 1.2816819226f}, {0.f, 0.f, 0.f}},
    {"Ta", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.0625846607f, 2.3930915569f, 2.6280684948f}, {2.4080467973f, 1.7413705864f, 1.9470377016f}},
    {"Te", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {7.3908396088f, 4.4821028985f, 2.6370708478f}, {3.2561412892f, 3.5273908133f, 3.2921683116f}},
    {"ThF4", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {1.8307187117f, 1.4422274283f, 1.3876488528f}, {0.f, 0.f, 0.f}},
    {"TiC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.7004673762f, 2.8374356509f, 2.5823030278f}, {3.2656905818f, 2.3515586388f, 2.1727857800f}},
    {"TiN", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {1.6484691607f, 1.1504482522f, 1.3797795097f}, {3.3684596226f, 1.9434888540f, 1.1020123347f}},
    {"TiO2", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.4566203131f, 2.8017076558f, 2.9051485020f}, {0.0001026662f, -0.0000897534f, 0.0006356902f}},
    {"VC", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {3.6575665991f, 2.7527298065f, 2.5326814570f}, {3.0683516659f, 2.1986687713f, 1.9631816252f}},
    {"VN", CONDUCTOR_PLAIN | CONDUCTOR_PALIK, {2.8656011588f, 2.1191817791f, 1.9400767149f}, {3.0323264950f, 2.0561075580f, 1.6162930914f}},
    {"V", CONDUCTOR_PALIK, {4.2775126218f, 3.5131538236f, 2.7611257461f}, {3.4911844504f, 2.8893580874f, 3.1116965117f}},
    {"W", CONDUCTOR_PLAIN, {4.3707029924f, 3.3002972445f, 2.9982666528f}, {3.5006778591f, 2.6048652781f, 2.2731930614f}},
};

int bsdf_lookup_conductor(const char *name, vec3 *eta, vec3 *k)
{
    /* Mitsuba's preset names are data file names, so matching is case-sensitive. */
    size_t n = strlen(name);
    int palik = n > 6 && strcmp(name + n - 6, "_palik") == 0;
    size_t base = palik ? n - 6 : n;
    for (size_t i = 0; i < sizeof conductor_table / sizeof conductor_table[0]; i++) {
        const char *entry = conductor_table[i].name;
        if (strlen(entry) != base || strncmp(name, entry, base) != 0)
            continue;
        if (!(conductor_table[i].variants & (palik ? CONDUCTOR_PALIK : CONDUCTOR_PLAIN)))
            return 0;
        *eta = conductor_table[i].eta;
        *k = conductor_table[i].k;
        return 1;
    }
    return 0;
}
