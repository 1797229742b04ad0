// indirect_model = octaves (Wrenninge et al. 2013's multiple-scattering octaves on half-angle
// slices): the light buffer's r, g, b carry achromatic transmittances T_1..T_3 of octaves 1..3
// (alpha = octave 0 = the direct term), each cleared to 1:
//   T_i' = blur(T_i) * exp(-b^i * sigma_t * dl);
// the eye sees sum_{i=1}^{N-1} a^i p_i(theta) T_i, p_i the phase with its mean cosine scaled
// by c^i (phase_octave: HG with g c^i; otherwise c^i p + (1 - c^i) / 4pi), times albedo^i
// (RGB, the sample's) when u_octave_albedo (octave_albedo).
#ifdef LIGHT_PASS
uniform vec3 u_octave_extinction;  // (b, b^2, b^3): octave i's extinction scale

vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
                           float dl) {
    return blurred * exp(-u_octave_extinction * sigma_t * dl);
}
#endif

#ifdef EYE_PASS
uniform vec3 u_octave_weight;     // (a, a^2, a^3), 0 beyond the octave count
uniform vec3 u_octave_phase;      // (c, c^2, c^3)
uniform bool u_octave_albedo;     // octave i also weighted by albedo^i

vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta) {
    vec3 indirect = vec3(0.0);
    vec3 albedo_power = vec3(1.0);
    for (int i = 0; i < 3; ++i) {
        float p = u_use_phase ? phase_octave(cos_theta, u_octave_phase[i]) : INV_4PI;
        if (u_octave_albedo) albedo_power *= albedo;
        indirect += albedo_power * (u_octave_weight[i] * p * light[i]);
    }
    return indirect;
}
#endif
