// Isotropic phase function: p = 1/4pi (scenes/phase.py Isotropic).
float phase(float cos_theta) {
    return INV_4PI;
}
