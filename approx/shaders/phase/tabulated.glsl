// Tabulated phase function: normalised p at evenly spaced cos theta in [-1, 1], linear between
// knots (Mitsuba tabphase; scenes/phase.py Tabulated.gl_table). u_phase_params.x = table size.
uniform vec4 u_phase_params;
uniform sampler2D u_phase_table;

float phase(float cos_theta) {
    float n = u_phase_params.x;
    float u = ((clamp(cos_theta, -1.0, 1.0) * 0.5 + 0.5) * (n - 1.0) + 0.5) / n;
    return textureLod(u_phase_table, vec2(u, 0.5), 0.0).r;
}
