// Light update (Kniss et al. 2003, pass 2): the slice seen from the light, written into the
// next light buffer (ping-pong). Direct light is attenuated by sigma_t along the light ray;
// what the buffer's rgb channels carry depends on INDIRECT_MODEL (scenes/settings.py
// indirect_model; the README, "Indirect models"):
//   paper:     T_indirect.rgb = blur(T_indirect) * exp(-tau_i * sigma_t * dl);
//   scattered: the scattered light S.rgb, stored as 1 - S (the buffers are cleared to 1, so a
//              cleared buffer holds no scattered light; the blur, a mean, commutes with 1 - x):
//              S' = blur(S) * exp(-tau_i * sigma_t * dl) + T_direct * (1 - exp(-sigma_t dl)) * albedo;
//   forward:   as scattered, S attenuated by the similarity-reduced extinction
//              tau_i * sigma_t * (1 - albedo * gbar) (gbar: the phase's mean cosine);
//   octaves:   achromatic transmittances T_1..T_3 of octaves 1..3 (r, g, b; alpha = octave 0
//              = the direct term): T_i' = blur(T_i) * exp(-b^i * sigma_t * dl).
// Texels whose light ray meets this slice outside the box carry the current value forward.
in vec3 v_world;
out vec4 f_light;                  // (indirect channels, T_direct)

uniform sampler2D u_light_buffer;  // the current buffer (light arriving at this slice)
uniform vec2 u_taps[MAX_TAPS];     // uv offsets at clip.w = 1
uniform int u_tap_count;
uniform float u_indirect_scale;
uniform vec3 u_octave_extinction;  // (b, b^2, b^3): octave i's extinction scale
uniform float u_mean_cosine;       // the phase function's mean cosine gbar

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec4 current = texelFetch(u_light_buffer, texel, 0);
    if (!inside_box(v_world)) {
        f_light = current;
        return;
    }
    vec3 tc = volume_coord(v_world);
    vec4 props = occupied(tc) ? light_properties(tc) : vec4(0.0);   // (indirect.rgb, extinction)
    float sigma_t = u_density_scale * props.a;
    float dl = travelled(light_direction_at(v_world));
    float direct = current.a * exp(-sigma_t * dl);
#if MODE == MODE_FULL || MODE == MODE_INDIRECT
    vec2 uv = (vec2(texel) + 0.5) / vec2(textureSize(u_light_buffer, 0));
    float w = (u_light_matrix * vec4(v_world, 1.0)).w;
    vec3 blurred = vec3(0.0);
    for (int i = 0; i < u_tap_count; ++i) {
        blurred += textureLod(u_light_buffer, uv + u_taps[i] / w, 0.0).rgb;
    }
    blurred /= float(u_tap_count);
#if INDIRECT_MODEL == INDIRECT_OCTAVES
    f_light = vec4(blurred * exp(-u_octave_extinction * sigma_t * dl), direct);
#elif INDIRECT_MODEL == INDIRECT_SCATTERED || INDIRECT_MODEL == INDIRECT_FORWARD
    vec3 albedo = occupied(tc) ? eye_properties(tc).rgb : vec3(0.0);
#if INDIRECT_MODEL == INDIRECT_FORWARD
    vec3 tau = u_indirect_scale * props.rgb * (1.0 - albedo * u_mean_cosine);
#else
    vec3 tau = u_indirect_scale * props.rgb;
#endif
    vec3 scattered = (1.0 - blurred) * exp(-tau * sigma_t * dl)
                   + current.a * (1.0 - exp(-sigma_t * dl)) * albedo;
    f_light = vec4(1.0 - scattered, direct);
#else
    f_light = vec4(blurred * exp(-u_indirect_scale * props.rgb * sigma_t * dl), direct);
#endif
#else
    f_light = vec4(current.rgb, direct);
#endif
}
