# A deployment scenario for Drake's own simulated iiwa driver stack as the arm
# (`sot2-drake cosim diagrams/deploy/panda_drake_iiwa.yaml --arm-side drake-iiwa`; docs/deploy.md):
# - a 7-joint arm that loads offline (the Panda of diagrams/robots/panda.yaml, its rotor inertias;
#   Drake's own iiwa model needs drake_models from the network);
# - control_period 0.005 = Drake's kIiwaLcmStatusPeriod (BuildIiwaControl's IIWA_STATUS period);
#   the SMC's gains of that period by smc_gains_for_period (Λ = 2/s, ω = 10/s);
# - the driver adds gravity from its own model, the arm's nominal description
#   (gravity_mass_scale 1): the controllers send τ − G(q_k) of their model; Drake's driver applies
#   a command from its simulator's first step after it arrives, which is the status time it
#   answers when the round trip is shorter than the lead the free-running simulator keeps
#   (one integrator step): no command_at_next_status;
# - no disturbances, no outage, the reference starting where the arm is.
name: panda_drake_iiwa
description: Panda at 5 ms against Drake's simulated iiwa driver (torque_only, gravity compensated by the driver).
arm: !RobotConfig {name: panda, rotor_inertia: [0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, -1.571, 0, 1.867, 0]}
initial_state: {on_reference: true}
controller: t2
control_period: 0.005
smc: {surface_gain: [2.0], feedback_bandwidth: 10.0}
driver: {compensates_gravity: true}
duration: 4.0
metrics: {transient: 2.0}
