// Henyey-Greenstein (1941): p = (1 - g^2) / (4pi (1 + g^2 - 2g cos)^{3/2}); u_phase_params.x = g.
uniform vec4 u_phase_params;

float phase(float cos_theta) {
    float g = u_phase_params.x;
    float denom = 1.0 + g * g - 2.0 * g * cos_theta;
    return INV_4PI * (1.0 - g * g) / (denom * sqrt(denom));
}
