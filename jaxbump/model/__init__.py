"""The arm and the objective: kinematics (eqs. 1-2, 4), the objective's terms (eqs. 5-9), the
chromosome and its decoding, and the exact checker that never looks at the surface."""
