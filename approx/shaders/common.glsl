// Shared by every pass: the box, volume lookup (with the paper's perturbation), the
// classification lookups, the light and the slicing. The phase function of the observer pass
// is one file of phase/ (scenes/phase.py's registry names it).
// Conventions: world box [-extent/2, extent/2]; volume coordinates tc in [0,1]^3;
// cos(theta) between the light's propagation direction and the direction toward the eye.

const float PI = 3.14159265358979;
const float INV_4PI = 0.0795774715459477;

uniform vec3 u_extent;            // box size, world units
uniform float u_density_scale;    // sigma_t = density_scale * extinction(value)

#ifdef PERTURB
uniform sampler3D u_noise;        // RGB noise in [0,1], GL_REPEAT (scenes/perturb.py)
uniform float u_perturb;          // amplitude, fraction of the box
uniform float u_perturb_frequency;
#endif

vec3 volume_coord(vec3 world) {
    vec3 tc = world / u_extent + 0.5;
#ifdef PERTURB
    tc += u_perturb * (2.0 * textureLod(u_noise, tc * u_perturb_frequency, 0.0).rgb - 1.0);
#endif
    return tc;
}

// The exact coverage test: proxy polygons are drawn slightly too large (geometry.expand_polygon).
bool inside_box(vec3 world) {
    return all(lessThanEqual(abs(world), 0.5 * u_extent));
}

// Empty-space skipping: 0 where a brick of voxels (dilated by one brick) has zero extinction.
// Brick k of BLOCK voxels covers tc in [BLOCK k / N, BLOCK (k + 1) / N]; the texture's
// ceil(N / BLOCK) texels cover [0, 1]: where a side is not a multiple of BLOCK (then
// OCCUPANCY_SCALED), u_occupancy_scale = N / (BLOCK ceil(N / BLOCK)) per axis maps one onto the
// other. (Only then: on llvmpipe the scaled lookup costs ~40 % of an unlit frame.)
uniform sampler3D u_occupancy;
#ifdef OCCUPANCY_SCALED
uniform vec3 u_occupancy_scale;
bool occupied(vec3 tc) { return textureLod(u_occupancy, tc * u_occupancy_scale, 0.0).r > 0.0; }
#else
bool occupied(vec3 tc) { return textureLod(u_occupancy, tc, 0.0).r > 0.0; }
#endif

// Transfer-function table (scenes.lookup_table): row 0 = (albedo.rgb, extinction),
// row 1 = (indirect.rgb, surface); knots at v = i/(N-1).
uniform sampler2D u_table;
uniform float u_table_size;

vec4 table_row(float v, float row) {
    float u = (clamp(v, 0.0, 1.0) * (u_table_size - 1.0) + 0.5) / u_table_size;
    return textureLod(u_table, vec2(u, row), 0.0);
}

#ifdef CLASSIFY_POST
uniform sampler3D u_scalar;
float eye_value;                  // the scalar eye_properties read last (indirect_colour's)
// (albedo.rgb, extinction) at volume coordinate tc
vec4 eye_properties(vec3 tc) {
    eye_value = textureLod(u_scalar, tc, 0.0).r;
    return table_row(eye_value, 0.25);
}
// indirect.rgb where eye_properties(tc) was read last (no second 3D fetch)
vec3 indirect_colour(vec3 tc) { return table_row(eye_value, 0.75).rgb; }
// (indirect.rgb, extinction)
vec4 light_properties(vec3 tc) {
    float v = textureLod(u_scalar, tc, 0.0).r;
    return vec4(table_row(v, 0.75).rgb, table_row(v, 0.25).a);
}
float surface_weight(vec3 tc) { return table_row(textureLod(u_scalar, tc, 0.0).r, 0.75).a; }
#else
uniform sampler3D u_eye_properties;    // classified voxels: (albedo.rgb, extinction)
uniform sampler3D u_light_properties;  // classified voxels: (indirect.rgb, extinction)
vec4 eye_properties(vec3 tc) { return textureLod(u_eye_properties, tc, 0.0); }
vec4 light_properties(vec3 tc) { return textureLod(u_light_properties, tc, 0.0); }
vec3 indirect_colour(vec3 tc) { return light_properties(tc).rgb; }
#endif

// The light: directional (direction of propagation, irradiance) or point (position, intensity).
uniform bool u_point_light;
uniform vec3 u_light_direction;
uniform vec3 u_light_position;
uniform vec3 u_light_power;       // irradiance (directional) or intensity W/sr (point)

vec3 light_direction_at(vec3 world) {
    return u_point_light ? normalize(world - u_light_position) : u_light_direction;
}

vec3 light_irradiance_at(vec3 world) {
    if (u_point_light) {
        vec3 r = world - u_light_position;
        return u_light_power / dot(r, r);
    }
    return u_light_power;
}

// Slicing: slice axis h, plane spacing d, and the opacity model.
uniform vec3 u_slice_axis;
uniform float u_slice_spacing;
uniform bool u_physical_opacity;  // true: distance travelled between slices, d / |cos|

float travelled(vec3 direction) {
    return u_physical_opacity ? u_slice_spacing / abs(dot(direction, u_slice_axis))
                              : u_slice_spacing;
}

// The slab a slice stands for: between its plane and the next one from the light. Its direct
// light enters at the light-side plane; the eye enters there too ("under") or at the other
// plane ("over", u_back_lit). slab_direct(tau_eye, tau_light) is the slab's single scattering
// relative to alpha * T_front (alpha = 1 - exp(-tau_eye)): with s the fraction of the slab
// crossed from the light-side plane, tau_eye * integral over s of exp(-tau_light s) times the
// eye's exp(-tau_eye s) (under) or exp(-tau_eye (1 - s)) (over), over alpha. Without
// SLAB_EXACT (slab = front): 1, the light-side plane's light for the whole slab (Kniss et al.
// 2003).
uniform bool u_back_lit;

// (1 - exp(-x)) / x, with its series where float32 rounding would bite
float one_minus_exp_over(float x) {
    return x < 1e-3 ? 1.0 - 0.5 * x + x * x / 6.0 : (1.0 - exp(-x)) / x;
}

float slab_direct(float tau_eye, float tau_light) {
#ifndef SLAB_EXACT
    return 1.0;
#endif
    if (!(tau_eye > 0.0)) return 1.0;
    float per_alpha = 1.0 / one_minus_exp_over(tau_eye);           // tau_eye / alpha
    if (!u_back_lit) return per_alpha * one_minus_exp_over(tau_eye + tau_light);
    float d = 0.5 * (tau_eye - tau_light);    // exp(-tau_l) - exp(-tau_e) = 2 e^(-mean) sinh(d)
    float shape = abs(d) < 1e-3 ? 1.0 + d * d / 6.0 : sinh(d) / d;
    return per_alpha * exp(-0.5 * (tau_eye + tau_light)) * shape;
}

// slab_direct per channel, for light attenuated by an optical depth per channel (the paper
// model's T_i).
vec3 slab_light(float tau_eye, vec3 tau_light) {
    return vec3(slab_direct(tau_eye, tau_light.r), slab_direct(tau_eye, tau_light.g),
                slab_direct(tau_eye, tau_light.b));
}

uniform mat4 u_light_matrix;      // world -> light-buffer clip coordinates

// The orthonormal frame (t1, t2) around the unit vector l, (t1, t2, l) right-handed: Duff et
// al., "Building an Orthonormal Basis, Revisited", JCGT 6(1), 2017, with sign(l.z) = +1 at 0
// (scenes/stencil.py:light_frame is the same formula). The learned field's light frame.
void light_frame(vec3 l, out vec3 t1, out vec3 t2) {
    float s = l.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (s + l.z);
    float b = l.x * l.y * a;
    t1 = vec3(1.0 + s * l.x * l.x * a, s * b, -s * l.x);
    t2 = vec3(b, s + l.y * l.y * a, -l.y);
}

#ifdef EYE_PASS
// The observer pass's current sample, set by eye.frag before it calls indirect_eye (for the
// models that look something up where the sample is): world position, volume coordinate (as
// the properties are read, perturbed or not), the unit direction toward the eye, and the
// optical depths of its slab along the eye ray and along the light ray (slab_direct's).
struct Observed { vec3 world; vec3 tc; vec3 to_eye; float tau_eye; float tau_light; };
Observed observed;
#endif
