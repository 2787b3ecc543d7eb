"""The engine: the parts a :class:`grainsim.Simulation` is made of, and how a step runs.

- :mod:`~grainsim.engine.particles`: the per-particle registry;
- :mod:`~grainsim.engine.neighbours`: the pair list, skin rule, history, reorders;
- :mod:`~grainsim.engine.engine`: :class:`~grainsim.engine.engine.Engine`, the parts
  composed, and the force evaluation;
- :mod:`~grainsim.engine.cpu_step`: the step order (CPU stepper);
- :mod:`~grainsim.engine.device`: the seam a device stepper uses;
- :mod:`~grainsim.engine.state`: the state dict; :mod:`~grainsim.engine.options`:
  options, defaults and their checks; :mod:`~grainsim.engine.observe` and
  :mod:`~grainsim.engine.observables`: what is measured;
  :mod:`~grainsim.engine.triggers`, :mod:`~grainsim.engine.writers`: outputs during a
  run; :mod:`~grainsim.engine.views`: the façade's read-only views.

The boundaries, sources and sinks plug in from :mod:`grainsim.boundaries`,
:mod:`grainsim.sources` and :mod:`grainsim.sinks`; what they share with the engine
(errors, add-on names, warnings, threads, regions) is :mod:`grainsim.base`, below
all of them.  This package imports nothing from the GPU code.
"""
