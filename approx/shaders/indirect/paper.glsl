// indirect_model = paper (Kniss et al. 2003, §5): the light buffer's rgb carry a blurred
// transmittance T_i (cleared to 1), attenuated per slice by the indirect attenuation tau_i:
//   T_i' = blur(T_i) * exp(-tau_i * sigma_t * dl);   the eye sees it isotropically, T_i / 4pi.
#ifdef LIGHT_PASS
uniform float u_indirect_scale;   // multiplier on tau_i

vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    return blurred * exp(-u_indirect_scale * props.rgb * sigma_t * dl);
}
#endif

#ifdef EYE_PASS
vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    return light.rgb * INV_4PI;
}
#endif
