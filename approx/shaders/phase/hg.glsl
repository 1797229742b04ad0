// Henyey-Greenstein (1941): p = (1 - g^2) / (4pi (1 + g^2 - 2g cos)^{3/2}); u_phase_params.x = g.
uniform vec4 u_phase_params;

float hg(float cos_theta, float g) {
    float denom = 1.0 + g * g - 2.0 * g * cos_theta;
    return INV_4PI * (1.0 - g * g) / (denom * sqrt(denom));
}

float phase(float cos_theta) { return hg(cos_theta, u_phase_params.x); }

// The phase of a scattering octave (indirect_model = octaves): eccentricity g * c.
#define PHASE_OCTAVE 1
float phase_octave(float cos_theta, float c) { return hg(cos_theta, c * u_phase_params.x); }
