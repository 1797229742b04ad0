// Light update (Kniss et al. 2003, pass 2): the slice seen from the light, written into the
// next light buffer (ping-pong). Direct light is attenuated by sigma_t along the light ray;
// what the buffer's rgb channels carry is the indirect model's: indirect/<model>.glsl, included
// before this file, defines (where the model's light_blur is set: LIGHT_BLUR)
//   vec3 indirect_light_update(vec3 blurred, vec4 current, vec4 props, vec3 tc, float sigma_t,
//                              float dl)
// (blurred: the mean of the perturbed taps of the current buffer's rgb; current: this texel of
// the current buffer; props: (indirect.rgb, extinction); dl: the light ray's path between
// slices); scenes/indirect.py registers the models (the README, "Indirect models"). A model
// whose buffer carries no blurred term (light_blur = False: learned) is compiled without
// LIGHT_BLUR and defines no update: no taps, and its channels are carried forward as they are.
// Texels whose light ray meets this slice outside the box carry the current value forward.
in vec3 v_world;
out vec4 f_light;                  // (indirect channels, T_direct)

uniform sampler2D u_light_buffer;  // the current buffer (light arriving at this slice)
uniform vec2 u_taps[MAX_TAPS];     // uv offsets at clip.w = 1
uniform int u_tap_count;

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
#if (MODE == MODE_FULL || MODE == MODE_INDIRECT) && defined(LIGHT_BLUR)
    vec2 uv = (vec2(texel) + 0.5) / vec2(textureSize(u_light_buffer, 0));
    float w = (u_light_matrix * vec4(v_world, 1.0)).w;
    vec3 blurred = vec3(0.0);
    for (int i = 0; i < u_tap_count; ++i) {
        blurred += textureLod(u_light_buffer, uv + u_taps[i] / w, 0.0).rgb;
    }
    blurred /= float(u_tap_count);
    f_light = vec4(indirect_light_update(blurred, current, props, tc, sigma_t, dl), direct);
#else
    f_light = vec4(current.rgb, direct);
#endif
}
