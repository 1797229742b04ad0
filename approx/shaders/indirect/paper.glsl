// indirect_model = paper (Kniss et al. 2003, §5): the light buffer's rgb carry a blurred
// transmittance T_i (cleared to 1), attenuated per slice by the indirect attenuation tau_i:
//   T_i' = blur(T_i) * exp(-tau_i * sigma_t * dl);   the eye sees it isotropically, T_i / 4pi.
// With slab = exact, T_i is what reaches the slab's light-side plane, and across the slab it
// falls as exp(-tau_i sigma_t dl s), as the direct light falls with sigma_t dl s: the eye sees
// it through slab_direct per channel (common.glsl), the slab's own integral (not in CAPTURE,
// which records the model's radiance at the sample itself).
uniform float u_indirect_scale;   // multiplier on tau_i

#ifdef LIGHT_PASS
vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    return blurred * exp(-u_indirect_scale * props.rgb * sigma_t * dl);
}
#endif

#ifdef EYE_PASS
vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    vec3 seen = light.rgb * INV_4PI;
#if defined(SLAB_EXACT) && !defined(CAPTURE)
    vec3 tau = u_indirect_scale * indirect_colour(observed.tc) * observed.tau_light;
    seen *= slab_light(observed.tau_eye, tau);
#endif
    return seen;
}
#endif
