// indirect_model = learned: a learned multiple-scattering field (scenes/field.py), computed by
// field.comp on a grid over the box: phi~ and E~ (in the light frame l, t1, t2) per channel, the
// fluence and first moment of the light that has scattered at least once, over the
// unattenuated irradiance E0. The light buffer carries only the direct light (its rgb are left
// as they are); the eye sees, per channel, the P1 in-scattered radiance
//   sigma_s / (4 pi) * E0 * max(0, phi~ + 3 gbar E~ . w_o),
// w_o toward the eye; eye.frag multiplies what indirect_eye returns by alpha * albedo * E0.
#ifdef LIGHT_PASS
vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    return current.rgb;
}
#endif

#ifdef EYE_PASS
// R^3 cells over the box, one texture per channel: (phi~, E~ . l, E~ . t1, E~ . t2). FIELD_GREY
// (approx/field.py: every evaluated cell grey) reads u_field_r alone: the three are equal.
uniform sampler3D u_field_r;
#ifndef FIELD_GREY
uniform sampler3D u_field_g;
uniform sampler3D u_field_b;
#endif
uniform float u_mean_cosine;      // gbar, the phase's mean cosine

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
    vec3 phi = outputs[0].xyz;
    vec3 e_dot = outputs[1].xyz * dot(l, observed.to_eye)
               + outputs[2].xyz * dot(t1, observed.to_eye)
               + outputs[3].xyz * dot(t2, observed.to_eye);
    float g = u_use_phase ? u_mean_cosine : 0.0;
    return max(phi + 3.0 * g * e_dot, 0.0) * INV_4PI;
}
#endif
