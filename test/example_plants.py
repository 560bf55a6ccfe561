"""Plants the tests share: a flexible joint with an inner torque loop (theory.plants)."""

FLEXIBLE = {'motor_inertia': 0.1, 'link_inertia': 0.09, 'joint_stiffness': 1e4,
            'joint_damping': 2.0, 'motor_damping': 0.3, 'link_damping': 0.1,
            'torque_gain': 1.5, 'torque_damping': 0.002, 'torque_rate': 3000.0}
"""I_m, I_l in kg m^2, k_j in Nm/rad, dampings in Nms/rad, K_T, D_T in s, the rate in Hz."""
