"""Training entry points: expert data generation (:mod:`trainers.generate`) and distillation (``trainers.distill``)."""
