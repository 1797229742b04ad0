// The observer pass's phase switch, and the phase of a scattering octave that the indirect
// models' indirect_eye use (included after phase/<type>.glsl, before indirect/<model>.glsl).
uniform bool u_use_phase;         // false: isotropic 1/4pi for every term

#ifndef PHASE_OCTAVE
// The phase of an octave whose mean cosine is c times the phase's: a mixture with isotropic
// (phase/hg.glsl defines its own: HG with g c).
float phase_octave(float cos_theta, float c) {
    return c * phase(cos_theta) + (1.0 - c) * INV_4PI;
}
#endif
