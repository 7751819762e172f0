"""The papers' experiments, built on the framework, the simulator and the skills: training,
teaching sessions, figures and demonstrations (``ad train``, ``ad teach``, ``ad figures``, ``ad demo``).
"""
