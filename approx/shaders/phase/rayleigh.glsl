// Rayleigh scattering: p = 3 (1 + cos^2) / (16 pi).
float phase(float cos_theta) {
    return 3.0 / (16.0 * PI) * (1.0 + cos_theta * cos_theta);
}
