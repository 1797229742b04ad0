// indirect_model = constant (a toy, registered by tests/test_approx.py): the light buffer's
// rgb carry a fixed fraction f of the direct transmittance that reached the previous slice,
//   I' = f * T_direct;   the eye sees it isotropically, I / 4pi.
#ifdef LIGHT_PASS
uniform float u_constant_fraction;   // f

vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    return vec3(u_constant_fraction * current.a);
}
#endif

#ifdef EYE_PASS
vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    return light.rgb * INV_4PI;
}
#endif
