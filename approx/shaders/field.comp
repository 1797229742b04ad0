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
// for the rest (the three channels at once, sharing every weight's load).
// Defines: FIELD_FEATURES (F), FIELD_WIDTH (H), FIELD_BLOCKS (K), FIELD_LEVELS, FIELD_STENCIL,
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

// The network as 4x4 blocks (approx/field.py:gl_weights), Q = ceil(H/4) hidden quads and
// P = ceil(F/4) input quads, in a uniform block (uniform loads: an SSBO is ~7x slower on
// llvmpipe; its size is checked against GL_MAX_UNIFORM_BLOCK_SIZE before this compiles). The
// MLP's loops run to uniforms (u_blocks, u_quads, u_in_quads), so the compiler keeps them rolled:
// unrolled, H = 24, K = 2 took ~20 s to compile and ran ~4x slower (register spills).
layout(std140) uniform Weights { vec4 wv[FIELD_VEC4S]; };
layout(rgba32f, binding = 0) writeonly uniform image3D u_field_r_out;
layout(rgba32f, binding = 1) writeonly uniform image3D u_field_g_out;
layout(rgba32f, binding = 2) writeonly uniform image3D u_field_b_out;
#ifdef WRITE_DESCRIPTOR
layout(std430, binding = 1) writeonly buffer Descriptor { float descriptor[]; };
#endif
// The cells to evaluate (approx/field.py:needed_cells), (z * R + y) * R + x; the others stay 0.
layout(std430, binding = 2) readonly buffer Cells { uint cells[]; };
uniform int u_count;                // how many
uniform int u_blocks;               // K  } the MLP's loop bounds: uniforms, so that the
uniform int u_quads;                // Q  } compiler keeps the loops rolled (the values are
uniform int u_in_quads;             // P  } the constants FIELD_BLOCKS, Q and P)

const int F = FIELD_FEATURES;
const int Q = (FIELD_WIDTH + 3) / 4;
const int P = (FIELD_FEATURES + 3) / 4;
const int NC = FIELD_CHANNEL_COUNT;
const int OFF_IN = 0;                        // Q x P blocks: the input layer, per-channel
                                             // columns 0
const int OFF_B_IN = OFF_IN + 4 * Q * P;     // Q: its bias (the normalisation folded in)
const int OFF_CHANNEL = OFF_B_IN + Q;        // NC x Q: its per-channel columns
const int OFF_BLOCKS = OFF_CHANNEL + NC * Q; // per block: W1 (Q x Q), b1 (Q), W2, b2
const int BLOCK = 8 * Q * Q + 2 * Q;
const int OFF_OUT = OFF_BLOCKS + FIELD_BLOCKS * BLOCK;   // Q blocks (4 outputs x 4 hidden)
const int OFF_B_OUT = OFF_OUT + 4 * Q;

mat4 block_at(int i) { return mat4(wv[i], wv[i + 1], wv[i + 2], wv[i + 3]); }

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

#if CHANNELS == 1
// The MLP for one channel from its input layer's output h (scenes/network.py:forward):
// (phi~, E~_l, E~_t1, E~_t2).
vec4 network(vec4 h[Q]) {
    for (int k = 0; k < u_blocks; ++k) {
        int base = OFF_BLOCKS + k * BLOCK;
        int base2 = base + 4 * Q * Q + Q;
        vec4 a[Q];
        for (int q = 0; q < u_quads; ++q) {
            vec4 s = wv[base + 4 * Q * Q + q];
            for (int p = 0; p < u_quads; ++p) s += block_at(base + 4 * (q * Q + p)) * h[p];
            a[q] = max(s, 0.0);
        }
        for (int q = 0; q < u_quads; ++q) {
            vec4 s = wv[base2 + 4 * Q * Q + q];
            for (int p = 0; p < u_quads; ++p) s += block_at(base2 + 4 * (q * Q + p)) * a[p];
            h[q] += s;
        }
    }
    vec4 o = wv[OFF_B_OUT];
    for (int p = 0; p < u_quads; ++p) o += block_at(OFF_OUT + 4 * p) * max(h[p], 0.0);
    return outputs(o);
}

#else
// The same for the three channels at once (h0, h1, h2: r, g, b), sharing every weight's load:
// the columns of the result.
mat4 network3(vec4 h0[Q], vec4 h1[Q], vec4 h2[Q]) {
    for (int k = 0; k < u_blocks; ++k) {
        int base = OFF_BLOCKS + k * BLOCK;
        int base2 = base + 4 * Q * Q + Q;
        vec4 a0[Q], a1[Q], a2[Q];
        for (int q = 0; q < u_quads; ++q) {
            vec4 b = wv[base + 4 * Q * Q + q];
            vec4 s0 = b, s1 = b, s2 = b;
            for (int p = 0; p < u_quads; ++p) {
                mat4 w = block_at(base + 4 * (q * Q + p));
                s0 += w * h0[p];
                s1 += w * h1[p];
                s2 += w * h2[p];
            }
            a0[q] = max(s0, 0.0);
            a1[q] = max(s1, 0.0);
            a2[q] = max(s2, 0.0);
        }
        for (int q = 0; q < u_quads; ++q) {
            vec4 b = wv[base2 + 4 * Q * Q + q];
            vec4 s0 = b, s1 = b, s2 = b;
            for (int p = 0; p < u_quads; ++p) {
                mat4 w = block_at(base2 + 4 * (q * Q + p));
                s0 += w * a0[p];
                s1 += w * a1[p];
                s2 += w * a2[p];
            }
            h0[q] += s0;
            h1[q] += s1;
            h2[q] += s2;
        }
    }
    vec4 o0 = wv[OFF_B_OUT], o1 = o0, o2 = o0;
    for (int p = 0; p < u_quads; ++p) {
        mat4 w = block_at(OFF_OUT + 4 * p);
        o0 += w * max(h0[p], 0.0);
        o1 += w * max(h1[p], 0.0);
        o2 += w * max(h2[p], 0.0);
    }
    return mat4(outputs(o0), outputs(o1), outputs(o2), vec4(0.0));
}
#endif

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
    // the input layer without the per-channel features, shared by the three channels
    vec4 x4[P];
    for (int p = 0; p < P; ++p) {
        for (int i = 0; i < 4; ++i) x4[p][i] = 4 * p + i < F ? feature[min(4 * p + i, F - 1)] : 0.0;
    }
    vec4 common_part[Q];
    for (int q = 0; q < u_quads; ++q) {
        vec4 s = wv[OFF_B_IN + q];
        for (int p = 0; p < u_in_quads; ++p) s += block_at(OFF_IN + 4 * (q * P + p)) * x4[p];
        common_part[q] = s;
    }
    mat4 result;   // column c: channel c's (phi, E_l, E_t1, E_t2)
    // Only the per-channel features differ between channels: CHANNELS = 1 runs on cells where
    // they read grey (approx/field.py:grey_cells), where one evaluation is the three channels'
    // exactly.
#if CHANNELS == 1
    vec4 h[Q];
    for (int q = 0; q < Q; ++q) {
        h[q] = common_part[q];
        for (int j = 0; j < NC; ++j) h[q] += wv[OFF_CHANNEL + j * Q + q] * chan[j].r;
    }
    vec4 o = network(h);
    result = mat4(o, o, o, vec4(0.0));
#else
    vec4 h0[Q], h1[Q], h2[Q];
    for (int q = 0; q < Q; ++q) {
        h0[q] = common_part[q];
        h1[q] = common_part[q];
        h2[q] = common_part[q];
        for (int j = 0; j < NC; ++j) {
            vec4 w = wv[OFF_CHANNEL + j * Q + q];
            h0[q] += w * chan[j].r;
            h1[q] += w * chan[j].g;
            h2[q] += w * chan[j].b;
        }
    }
    result = network3(h0, h1, h2);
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
