"""Renderers under test that are not ours, measured like our models: VTK's volumetric scattering."""
