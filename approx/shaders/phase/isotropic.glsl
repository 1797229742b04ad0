// Isotropic phase function: p = 1/4pi (scenes/phase.py Isotropic). The value arrives as a
// uniform (u_phase_params.x), not a constant, so the compiler folds nothing into the direct
// term: the arithmetic is the same for every phase function.
uniform vec4 u_phase_params;

float phase(float cos_theta) {
    return u_phase_params.x;
}
