"""Vehicle state, motors, servos and the 6-DOF rigid body, batched over N drones.

API CONTRACT (skeleton; implementation pending). Pure functions: tensors in, tensors out,
physical parameters keyword-only or in `DynamicsParams` (built once from the config).

Model (SPEC §2, §4):
- Newton-Euler about the CoG: m dv_w/dt = R f_b + m g e_z;  I dw_b/dt = tau_b - w_b x I w_b.
- Motor i at r_i (body, relative to the folded CoG), thrust f_i along -z_b; rotor reaction torque
  -s_i ct f_i about z_b with s_i = +1 for CW rotors 1, 3 (spin vector along +z_b) and -1 for 2, 4.
- Rotor gyroscopic torque -w_b x (J_R Omega_r e_z), Omega_r = sum_i s_i Omega_i,
  Omega_i = rotor_speed_max sqrt(f_i / f_max).
- First-order motor lag, exact discretization: f <- f + (f_cmd - f)(1 - exp(-dt/tau)).
- Servo: a K-step delay line (K = round(delay/dt_control)) then a rate limit on the opening.
- Wing force (flat plate, `aero.py`) at the membrane centroid; body drag -1/2 rho CdA |v| v.
- CoG shift: the CoG moves back by (m_wing/m) * wing_cog_shift * opening along x_b; all moment
  arms are taken about the shifted CoG. Inertia change and the shift's own rate are ignored.
"""
