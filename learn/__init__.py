"""Training the learned multiple-scattering field (``indirect_model = "learned"``).

``learn/families.py`` draws procedural training scenes from documented seed ranges,
``learn/dataset.py`` probes them (``reference.probe``) into descriptor/target arrays,
``learn/train.py`` fits ``scenes/network.py``'s residual MLP with PyTorch (an optional
dependency: the ``train`` extra) and writes the weights and their manifest, and
``learn/evaluate.py`` measures the trained field's images against the reference on held-out
draws and library scenes. Imports ``scenes``, ``reference`` and ``approx``; ``reports`` and
``volumelight`` may import it.

References
----------
Kallweit et al., "Deep Scattering: Rendering Atmospheric Clouds with Radiance-Predicting
Neural Networks", ACM TOG 36(6), 2017.
"""
