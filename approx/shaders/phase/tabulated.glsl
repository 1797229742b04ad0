// Tabulated phase function: normalised p at evenly spaced cos theta in [-1, 1], one texel per
// knot, linear between knots (Mitsuba tabphase; scenes/phase.py Tabulated.gl_table). The knot
// count is the texture's width, so a table resampled to the GL's limit still lines up.
uniform vec4 u_phase_params;
uniform sampler2D u_phase_table;

float phase(float cos_theta) {
    float n = float(textureSize(u_phase_table, 0).x);
    float u = ((clamp(cos_theta, -1.0, 1.0) * 0.5 + 0.5) * (n - 1.0) + 0.5) / n;
    return textureLod(u_phase_table, vec2(u, 0.5), 0.0).r;
}
