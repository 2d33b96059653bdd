# A robot that is not its datasheet, for the identification walk-through (README,
# "From a bag to a model"): the simulator's plant is heavier, has more inertia, a
# stronger back-EMF, a narrower track and more friction than the nominal robot of
# config/paper.yaml + corrections.yaml, which the followers keep using.
/plant_simulator:
  ros__parameters:
    robot:
      m_c: 13.0       # kg (nominal 10)
      I_c: 4.2        # kg m^2 (nominal 3)
      K_b: 0.023      # V s/rad (nominal 0.019)
      b: 0.38         # m (nominal 0.4)
    plant:
      friction_viscous: 0.8   # (nominal 0.5)
      friction_coulomb: 1.1   # (nominal 0.8)
