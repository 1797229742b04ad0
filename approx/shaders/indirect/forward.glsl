// indirect_model = forward: as scattered (S stored as 1 - S), S attenuated by the
// similarity-reduced extinction tau_i * sigma_t * (1 - albedo * gbar), gbar the phase's mean
// cosine:
//   S' = blur(S) * exp(-tau_i (1 - albedo gbar) * sigma_t * dl) + T_direct (1 - exp(-sigma_t dl)) albedo;
// the eye sees it through p_c(theta), the phase with its mean cosine scaled by c (octave_c).
#ifdef LIGHT_PASS
uniform float u_indirect_scale;   // multiplier on tau_i
uniform float u_mean_cosine;      // the phase function's mean cosine gbar

vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    vec3 albedo = occupied(tc) ? eye_properties(tc).rgb : vec3(0.0);
    vec3 tau = u_indirect_scale * props.rgb * (1.0 - albedo * u_mean_cosine);
    vec3 scattered = (1.0 - blurred) * exp(-tau * sigma_t * dl)
                   + current.a * (1.0 - exp(-sigma_t * dl)) * albedo;
    return 1.0 - scattered;
}
#endif

#ifdef EYE_PASS
uniform float u_octave_c;         // c: the scale of the phase's mean cosine

vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    return (1.0 - light.rgb) * (u_use_phase ? phase_octave(cos_theta, u_octave_c) : INV_4PI);
}
#endif
