// indirect_model = learned: a learned multiple-scattering field (scenes/field.py), computed by
// field.comp on a grid over the box: phi~ and E~ (in the light frame l, t1, t2) per channel, the
// fluence and first moment of the light that has scattered at least once, over the
// unattenuated irradiance E0. The light buffer carries only the direct light (its rgb are left
// as they are); the eye sees, per channel, the in-scattered radiance of the HG-lobe closure
//   sigma_s * E0 * phi~ * HG(e . w_o; gbar A),   A = |E~| / phi~,  e = E~ / |E~|
// (the arriving light taken as an HG lobe of mean cosine A about e, which has the predicted
// fluence and first moment; convolved with the phase's HG of gbar it is HG of gbar A:
// Funk-Hecke, both being Legendre series with coefficients A^l and gbar^l), w_o toward the
// eye; eye.frag multiplies what indirect_eye returns by alpha * albedo * E0. No light update:
// the model's light_blur is False, so light.frag carries the buffer's rgb forward untouched.

#ifdef EYE_PASS
// R^3 cells over the box, one texture per channel: (log phi~, (E~ . l, E~ . t1, E~ . t2) / phi~),
// interpolated trilinearly in that form (scenes/field.py:stored). FIELD_GREY
// (approx/field.py: every evaluated cell grey) reads u_field_r alone: the three are equal.
uniform sampler3D u_field_r;
#ifndef FIELD_GREY
uniform sampler3D u_field_g;
uniform sampler3D u_field_b;
#endif
uniform float u_mean_cosine;      // gbar, the phase's mean cosine
// The lobe's largest mean cosine (scenes.field.LOBE_MAX_A): HG(cos; k) peaks as (1 + k) /
// (1 - k)^2, kept finite in float32.
const float LOBE_MAX_A = 0.999;

vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    vec3 tc = observed.tc;
    vec3 l = light_direction_at(observed.world);
    vec3 t1, t2;
    light_frame(l, t1, t2);
    vec4 red = textureLod(u_field_r, tc, 0.0);
#ifdef FIELD_GREY
    vec4 green = red, blue = red;
#else
    vec4 green = textureLod(u_field_g, tc, 0.0);
    vec4 blue = textureLod(u_field_b, tc, 0.0);
#endif
    mat4 outputs = transpose(mat4(red, green, blue, vec4(0.0)));   // row k: output k, per channel
    // the textures hold log phi~ and the mean direction r = E~ / phi~ (|r| < 1: the lobe's A)
    vec3 phi = exp(outputs[0].xyz);
    vec3 r_dot = outputs[1].xyz * dot(l, observed.to_eye)
               + outputs[2].xyz * dot(t1, observed.to_eye)
               + outputs[3].xyz * dot(t2, observed.to_eye);
    vec3 r_len = sqrt(outputs[1].xyz * outputs[1].xyz + outputs[2].xyz * outputs[2].xyz
                      + outputs[3].xyz * outputs[3].xyz);
    float g = u_use_phase ? u_mean_cosine : 0.0;
    vec3 k = g * min(r_len, vec3(LOBE_MAX_A));
    vec3 cos_e = clamp(r_dot / max(r_len, vec3(1e-30)), -1.0, 1.0);   // 0 / 0 reads as 0
    vec3 d = 1.0 + k * k - 2.0 * k * cos_e;
    return phi * (1.0 - k * k) / (d * sqrt(d)) * INV_4PI;
}
#endif
