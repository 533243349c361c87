# Thesis reproduction manifest: which specs and seeds regenerate each table or figure.
#
#   pirem sweep experiments/thesis.yaml --profile quick     # CI reproduction job
#   pirem sweep experiments/thesis.yaml --profile full      # every table, five seeds
#
# Spec paths are relative to this file.  A study's `seeds` give the seeds per profile
# (a profile it does not name skips it); a spec line {spec: ..., seeds: {...}}
# overrides them.  Adding a spec is one line in its study.
profiles:
  quick: pendulum (six algorithms, three seeds), the model plan on the 1D sponge plate and the rigid-ball control study with open- and closed-loop PIREM-iLQR in 1D and 2D (one seed); a few minutes on two cores
  full: every study below with five seeds
studies:
  pendulum:
    regenerates: [table 3.1, table 3.2, figure 3.2]
    seeds: {quick: [0, 1, 2], full: [0, 1, 2, 3, 4]}
    specs:
      - pendulum/ilqr.yaml
      - pendulum/pilco.yaml
      - pendulum/pirem.yaml
      - pendulum/pilco-ilqr.yaml
      - pendulum/pirem-ilqr-open.yaml
      - pendulum/pirem-ilqr-closed.yaml
  ball_plate_1d:
    regenerates: [table 3.5, table 3.6, figure 3.2]
    seeds: {quick: [0], full: [0, 1, 2, 3, 4]}
    specs:
      # the sponge ball (a deformable ball, as the thesis' Bullet study); success: the policy holds
      - {spec: ball_plate_1d/pirem-ilqr-closed.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d/pirem-ilqr-open.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d/pilco.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d/pirem.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d/pilco-ilqr.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - ball_plate_1d/ilqr.yaml                                              # the model plan alone
      # control study: the rigid ball, which the model describes exactly (its own report rows)
      - ball_plate_1d_rigid/pirem-ilqr-open.yaml
      - ball_plate_1d_rigid/pirem-ilqr-closed.yaml
      - {spec: ball_plate_1d_rigid/pilco.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d_rigid/pirem.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_1d_rigid/pilco-ilqr.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
  ball_plate_2d:
    regenerates: [table 3.3, table 3.4, figure 3.2]
    seeds: {quick: [0], full: [0, 1, 2, 3, 4]}
    specs:
      - {spec: ball_plate_2d/pirem-ilqr-closed.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d/pirem-ilqr-open.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d/pilco.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d/pirem.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d/pilco-ilqr.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d/ilqr.yaml, seeds: {full: [0]}}                    # the model plan alone
      - ball_plate_2d_rigid/pirem-ilqr-open.yaml
      - ball_plate_2d_rigid/pirem-ilqr-closed.yaml
      - {spec: ball_plate_2d_rigid/pilco.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d_rigid/pirem.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
      - {spec: ball_plate_2d_rigid/pilco-ilqr.yaml, seeds: {full: [0, 1, 2, 3, 4]}}
  robot:
    regenerates: [figure 3.7, figure 3.8, figure 3.9, figure 3.10, figure 3.12]   # and the robot-study table
    seeds: {full: [0, 1, 2, 3, 4]}
    specs:
      - robot/sponge-pirem-ilqr-closed.yaml
      - robot/sponge-pilco-ilqr.yaml
      - robot/sponge-pirem-ilqr-open.yaml
      - robot/sponge-pilco.yaml
      - robot/water-pirem-ilqr-closed.yaml
      - robot/water-pilco-ilqr.yaml
      - robot/water-pirem-ilqr-open.yaml
      - robot/water-pilco.yaml
      - robot/rice-pirem-ilqr-closed.yaml
      - robot/rice-pilco-ilqr.yaml
      - robot/rice-pirem-ilqr-open.yaml
      - robot/rice-pilco.yaml
