// indirect_model = scattered: the light buffer's rgb carry only light that has scattered at
// least once, S, stored as 1 - S (the buffers are cleared to 1, so a cleared buffer holds no
// scattered light; the blur, a mean, commutes with 1 - x):
//   S' = blur(S) * exp(-tau_i * sigma_t * dl) + T_direct * (1 - exp(-sigma_t dl)) * albedo;
// the eye sees it isotropically, S / 4pi.
#ifdef LIGHT_PASS
uniform float u_indirect_scale;   // multiplier on tau_i

vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    vec3 albedo = occupied(tc) ? eye_properties(tc).rgb : vec3(0.0);
    vec3 tau = u_indirect_scale * props.rgb;
    vec3 scattered = (1.0 - blurred) * exp(-tau * sigma_t * dl)
                   + current.a * (1.0 - exp(-sigma_t * dl)) * albedo;
    return 1.0 - scattered;
}
#endif

#ifdef EYE_PASS
vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    return (1.0 - light.rgb) * INV_4PI;
}
#endif
