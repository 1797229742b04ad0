// The learned multiple-scattering field (indirect_model = learned): at cell centres x of an R^3
// grid over the box, the descriptor (scenes/stencil.py: a light-oriented hierarchical sigma_t
// stencil, the optical depth toward the light, the channel's albedo and absorption, gbar) and
// the residual MLP (scenes/network.py), per colour channel; written as three RGBA32F images,
// one per channel (r, g, b): (log phi~, (E~.l, E~.t1, E~.t2) / phi~), phi~ and E~ over E0 (the
// unattenuated irradiance), the form the observer pass interpolates (an exponential fall of
// phi~ is then exact: scenes/field.py:stored). Runs when the light, the transfer function, the
// medium or the volume changes, never for a camera-only frame.
// One invocation per cell of a list (approx/field.py:needed_cells: the cells some eye sample
// with sigma_t > 0 reads; the others stay 0), in two programs: CHANNELS = 1 for cells whose
// per-channel features are grey (one evaluation gives the three channels exactly), CHANNELS = 3
// for the rest (the three channels one after another).
// Defines: FIELD_FEATURES (F), FIELD_WIDTH (H), FIELD_LEVELS, FIELD_STENCIL,
// FIELD_CHANNEL (the first of the FIELD_CHANNEL_COUNT per-channel features: albedo, absorb0..3,
// tau_absorb) / FIELD_G / FIELD_TAU (feature indices), MARCH_STEPS, MARCH_LEVEL, LOCAL_SIZE,
// CHANNELS; WRITE_DESCRIPTOR also stores every descriptor (the tests compare it with numpy's).
layout(local_size_x = LOCAL_SIZE) in;

#if FIELD_LEVELS != 4 || FIELD_STENCIL != 7 || FIELD_CHANNEL_COUNT != 6
#error "field.comp reads four mip levels with a 7-point stencil and 6 per-channel features"
#endif

// Level l: box-filtered sigma_t (world units^-1), max(1, R >> l) cells per side plus one cell of
// zeros around them (scenes/stencil.py:pyramid).
uniform sampler3D u_mip0;
uniform sampler3D u_mip1;
uniform sampler3D u_mip2;
uniform sampler3D u_mip3;
// Level l of the absorption sigma_a = sigma_t (1 - albedo) per channel (rgb) with level l's
// sigma_t in alpha, padded the same way: one fetch where both are read at one point (the
// stencil's centre, the march toward the light).
uniform sampler3D u_absorb0;
uniform sampler3D u_absorb1;
uniform sampler3D u_absorb2;
uniform sampler3D u_absorb3;
uniform sampler3D u_field_albedo;   // box-filtered albedo, R per side
uniform int u_resolution;           // R
uniform float u_cell;               // c = max(extent) / R, world units
uniform float u_g;                  // the phase's mean cosine (an input feature)

// The network: network_input and network_channel, generated with its weights as constants
// (approx/mlp.py) and compiled in before this file.
layout(rgba32f, binding = 0) writeonly uniform image3D u_field_r_out;
layout(rgba32f, binding = 1) writeonly uniform image3D u_field_g_out;
layout(rgba32f, binding = 2) writeonly uniform image3D u_field_b_out;
#ifdef WRITE_DESCRIPTOR
layout(std430, binding = 1) writeonly buffer Descriptor { float descriptor[]; };
#endif
// The cells to evaluate (approx/field.py:needed_cells), (z * R + y) * R + x; the others stay 0.
layout(std430, binding = 2) readonly buffer Cells { uint cells[]; };
uniform int u_count;                // how many

const int F = FIELD_FEATURES;
const int Q = (FIELD_WIDTH + 3) / 4;
const int NC = FIELD_CHANNEL_COUNT;

vec3 padded(vec3 world, ivec3 size) {       // volume coordinate in a padded level
    vec3 n = vec3(size) - 2.0;
    return ((world / u_extent + 0.5) * n + 1.0) / (n + 2.0);
}

// The march toward the light reads level MARCH_LEVEL's (sigma_a.rgb, sigma_t).
#if MARCH_LEVEL == 0
#define MARCH_TEXTURE u_absorb0
#elif MARCH_LEVEL == 1
#define MARCH_TEXTURE u_absorb1
#elif MARCH_LEVEL == 2
#define MARCH_TEXTURE u_absorb2
#else
#define MARCH_TEXTURE u_absorb3
#endif

// World distance from x toward the light (along -l) to the box, or to a point light if nearer.
float exit_distance(vec3 x, vec3 l) {
    vec3 hb = 0.5 * u_extent;
    float t = 1e30;
    for (int i = 0; i < 3; ++i) {
        if (-l[i] > 0.0) t = min(t, (hb[i] - x[i]) / -l[i]);
        else if (-l[i] < 0.0) t = min(t, (-hb[i] - x[i]) / -l[i]);
    }
    t = max(t, 0.0);
    return u_point_light ? min(t, length(x - u_light_position)) : t;
}

// The achromatic features into feature[] and the per-channel ones into chan[] (scenes/
// stencil.py:features; main() sets chan[0], the albedo): absorb0..3, tau_absorb.
void stencil_features(vec3 x, inout float feature[FIELD_FEATURES], out vec3 chan[NC]) {
    vec3 l = light_direction_at(x);
    vec3 t1, t2;
    light_frame(l, t1, t2);
    vec3 directions[7] = vec3[7](vec3(0.0), l, -l, t1, -t1, t2, -t2);
    // Level by level, each with its own samplers named at compile time (and the march's
    // MARCH_TEXTURE): a loop over the levels choosing its sampler by an if-chain at run time
    // made the whole pass ~1.3x slower on llvmpipe (64^3 cells: 0.29 s against 0.22 s).
#define STENCIL_LEVEL(level, mip, absorb)                                                       \
    {                                                                                          \
        float s = u_cell * float(1 << level);                                                  \
        vec4 centre = textureLod(absorb, padded(x, textureSize(absorb, 0)), 0.0);              \
        feature[level * 7] = log(1.0 + centre.a * s);                                          \
        ivec3 size = textureSize(mip, 0);                                                      \
        for (int d = 1; d < 7; ++d) {                                                          \
            float sigma = textureLod(mip, padded(x + s * directions[d], size), 0.0).r;         \
            feature[level * 7 + d] = log(1.0 + sigma * s);                                     \
        }                                                                                      \
        chan[1 + level] = log(1.0 + centre.rgb * s);                                           \
    }
    STENCIL_LEVEL(0, u_mip0, u_absorb0)
    STENCIL_LEVEL(1, u_mip1, u_absorb1)
    STENCIL_LEVEL(2, u_mip2, u_absorb2)
    STENCIL_LEVEL(3, u_mip3, u_absorb3)
#undef STENCIL_LEVEL
    float t_exit = exit_distance(x, l);
    vec4 tau = vec4(0.0);    // (tau_a.rgb, tau) / step
    ivec3 size = textureSize(MARCH_TEXTURE, 0);
    for (int k = 0; k < MARCH_STEPS; ++k) {
        vec3 q = x - ((float(k) + 0.5) / float(MARCH_STEPS) * t_exit) * l;
        tau += textureLod(MARCH_TEXTURE, padded(q, size), 0.0);
    }
    float step = t_exit / float(MARCH_STEPS);
    feature[FIELD_TAU] = log(1.0 + tau.a * step);
    chan[NC - 1] = log(1.0 + tau.rgb * step);
}

// The output layer's activations o -> (phi~, E~_l, E~_t1, E~_t2) (scenes/network.py:outputs).
vec4 outputs(vec4 o) {
    float phi = max(o.x, 0.0) + log(1.0 + exp(-abs(o.x)));      // softplus
    return vec4(phi, phi * o.yzw / (1.0 + length(o.yzw)));
}

void main() {
    if (int(gl_GlobalInvocationID.x) >= u_count) return;
    int index = int(cells[gl_GlobalInvocationID.x]);
    int R = u_resolution;
    ivec3 id = ivec3(index % R, (index / R) % R, index / (R * R));
    vec3 x = ((vec3(id) + 0.5) / float(R) - 0.5) * u_extent;
    float feature[FIELD_FEATURES];
    vec3 chan[NC];
    stencil_features(x, feature, chan);
    chan[0] = textureLod(u_field_albedo, x / u_extent + 0.5, 0.0).rgb;
    feature[FIELD_G] = u_g;
    for (int j = 0; j < NC; ++j) feature[FIELD_CHANNEL + j] = 0.0;
    vec4 common_part[Q];   // the input layer without the per-channel features: shared
    network_input(feature, common_part);
    mat4 result;           // column c: channel c's (phi, E_l, E_t1, E_t2)
    float channel[NC];
    // Only the per-channel features differ between channels: CHANNELS = 1 runs on cells where
    // they read grey (approx/field.py:grey_cells), where one evaluation is the three channels'
    // exactly.
#if CHANNELS == 1
    for (int j = 0; j < NC; ++j) channel[j] = chan[j].r;
    vec4 o = outputs(network_channel(common_part, channel));
    result = mat4(o, o, o, vec4(0.0));
#else
    for (int c = 0; c < 3; ++c) {
        for (int j = 0; j < NC; ++j) channel[j] = chan[j][c];
        result[c] = outputs(network_channel(common_part, channel));
    }
    result[3] = vec4(0.0);
#endif
#ifdef WRITE_DESCRIPTOR
    for (int c = 0; c < 3; ++c) {
        int at = (index * 3 + c) * F;
        for (int f = 0; f < F; ++f) {
            bool per_channel = f >= FIELD_CHANNEL && f < FIELD_CHANNEL + NC;
            descriptor[at + f] = per_channel ? chan[min(max(f - FIELD_CHANNEL, 0), NC - 1)][c]
                                             : feature[f];
        }
    }
#endif
    // stored as the observer pass interpolates it (scenes/field.py:stored): log phi~, E~ / phi~
    for (int c = 0; c < 3; ++c) {
        float phi = max(result[c].x, 1e-30);
        result[c] = vec4(log(phi), result[c].yzw / phi);
    }
    imageStore(u_field_r_out, id, result[0]);
    imageStore(u_field_g_out, id, result[1]);
    imageStore(u_field_b_out, id, result[2]);
}
