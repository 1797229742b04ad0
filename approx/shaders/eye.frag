// Observer update (Kniss et al. 2003, pass 1): the slice's contribution to the eye buffer,
//   alpha_eye * albedo * E * (p(theta) T_direct + L_indirect) * ((1 - S) + S f_s),
// premultiplied; the blend state composites it front to back ("under") or back to front
// ("over"). The light buffer holds (indirect channels, T_direct) for this slice; L_indirect is
// the indirect model's: indirect/<model>.glsl, included before this file, defines
//   vec3 indirect_eye(vec4 light, vec3 albedo, float cos_theta)
// (light: the light buffer here; albedo: the sample's; the paper's is T_indirect / 4pi), and
// may use phase_octave and u_use_phase (phase_octave.glsl), and `observed` (common.glsl: the
// sample's world position, volume coordinate and direction toward the eye).
// Without a light buffer: unlit = alpha_eye * albedo * E * p(theta), the direct term without
// shadows (emission-absorption); gradient = unlit * f_s, surface shading with S = 1 everywhere.
// CAPTURE (approx/capture.py; full and indirect modes): instead of the contribution, write
// unblended E * L_indirect -- per unit sigma_s, the model's in-scattered radiance of orders
// >= 2 toward the eye, before surface shading -- and the sample's world position, where
// sigma_t > 0 (alpha 1; nothing is written elsewhere).
layout(location = 0) out vec4 f_color;
#ifdef CAPTURE
layout(location = 1) out vec4 f_world;
#endif

uniform bool u_orthographic;
uniform vec3 u_eye;               // perspective: eye position
uniform vec3 u_forward;           // orthographic: view direction
uniform vec2 u_viewport;          // eye-buffer size, pixels
uniform mat3 u_plane_map;         // this slice's plane, as seen through the pixels: the eye ray
uniform vec3 u_plane_w;           // through NDC (x, y) meets it at u_plane_map (1, x, y) /
                                  // dot(u_plane_w, (1, x, y)) (geometry.plane_maps)

// The sample: the pixel centre's eye ray met with the slice plane, from gl_FragCoord alone —
// never interpolated over the proxy polygon, so that which polygon covers a pixel (the box's
// slice, or a tight one) cannot move the sample, not even in its last bit.
vec3 sample_point() {
    vec3 ndc = vec3(1.0, gl_FragCoord.xy / u_viewport * 2.0 - 1.0);
    return u_plane_map * ndc / dot(u_plane_w, ndc);
}

uniform sampler2D u_light_buffer;
#ifdef SURFACE
uniform sampler3D u_surface;      // (gradient of the scalar, world units; S for pre)
uniform vec4 u_blinn_phong;       // ambient, diffuse, specular, shininess

float blinn_phong(vec3 gradient, vec3 to_light, vec3 to_eye) {
    float m = length(gradient);
    if (m < 1e-6) return 1.0;     // no normal in uniform regions: unshaded
    vec3 n = -gradient / m;
    if (dot(n, to_eye) < 0.0) n = -n;
    vec3 half_vector = normalize(to_light + to_eye);
    return u_blinn_phong.x + u_blinn_phong.y * max(dot(n, to_light), 0.0)
         + u_blinn_phong.z * pow(max(dot(n, half_vector), 0.0), u_blinn_phong.w);
}
#endif

void main() {
    vec3 v_world = sample_point();
    if (!inside_box(v_world)) discard;
    vec3 tc = volume_coord(v_world);
    if (!occupied(tc)) discard;    // sigma_t = 0: nothing to add (exact)
    vec3 ray = u_orthographic ? u_forward : normalize(v_world - u_eye);
    vec4 props = eye_properties(tc);                 // (albedo.rgb, extinction)
    float alpha = 1.0 - exp(-u_density_scale * props.a * travelled(ray));
#if MODE == MODE_TRANSMITTANCE
    f_color = vec4(0.0, 0.0, 0.0, alpha);
#else
    vec3 to_light = -light_direction_at(v_world);
    vec3 radiance = light_irradiance_at(v_world);
#if MODE == MODE_UNLIT || MODE == MODE_GRADIENT
    radiance *= u_use_phase ? phase(dot(-to_light, -ray)) : INV_4PI;
#else
    vec4 clip = u_light_matrix * vec4(v_world, 1.0);
    vec4 light = textureLod(u_light_buffer, clip.xy / clip.w * 0.5 + 0.5, 0.0);
    float direct_phase = u_use_phase ? phase(dot(-to_light, -ray)) : INV_4PI;
    float transport = 0.0;
    vec3 indirect = vec3(0.0);
    float sigma_t = u_density_scale * props.a;
    float tau_eye = sigma_t * travelled(ray), tau_light = sigma_t * travelled(-to_light);
#if MODE == MODE_FULL || MODE == MODE_DIRECT
    transport = direct_phase * light.a * slab_direct(tau_eye, tau_light);
#endif
#if MODE == MODE_FULL || MODE == MODE_INDIRECT
    observed = Observed(v_world, tc, -ray, tau_eye, tau_light);
    indirect = indirect_eye(light, props.rgb, dot(-to_light, -ray));
#ifdef CAPTURE
    if (!(props.a > 0.0)) discard;
    f_color = vec4(radiance * indirect, 1.0);    // radiance: light_irradiance_at(v_world) here
    f_world = vec4(v_world, 1.0);
    return;
#endif
#endif
    radiance *= transport + indirect;
#endif
#ifdef SURFACE
    vec4 surface = textureLod(u_surface, tc, 0.0);
#if MODE == MODE_GRADIENT
    float S = 1.0;
#elif defined(CLASSIFY_POST)
    float S = surface_weight(tc);
#else
    float S = surface.a;
#endif
    radiance *= (1.0 - S) + S * blinn_phong(surface.xyz, to_light, -ray);
#endif
    f_color = vec4(alpha * props.rgb * radiance, alpha);
#endif
}
