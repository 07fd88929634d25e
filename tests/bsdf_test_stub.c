/* Test-only stand-in for transport/texture.c, so test_bsdf.c links on its own:
 * constant textures return their value, anything else black. */
#include "transport/scene.h"

vec3 texture_eval(const texture *tex, vec2 uv)
{
    (void)uv;
    return tex->kind == TEXTURE_CONSTANT ? tex->value : v3s(0.f);
}
