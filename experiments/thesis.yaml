# Thesis reproduction manifest: which specs and seeds regenerate each table or figure.
#
#   pirem sweep experiments/thesis.yaml --profile quick     # CI reproduction job
#   pirem sweep experiments/thesis.yaml --profile full      # every table, five seeds
#
# Spec paths are relative to this file.  A study's `seeds` give the seeds per profile
# (a profile it does not name skips it); a spec line {spec: ..., seeds: {...}}
# overrides them.  Adding a spec is one line in its study.  Not covered yet (the specs
# do not exist): PIREM, PILCO-iLQR and open-loop PIREM-iLQR on the 1D plate (tables
# 3.5/3.6), the five learning algorithms on the 2D plate (tables 3.3/3.4, only the
# iLQR baseline), and the robot study with the KUKA arm and the four balls (figures
# 3.10-3.13).
profiles:
  quick: pendulum (six algorithms, three seeds), the 1D plate (iLQR and closed-loop PIREM-iLQR) and the 2D plate (iLQR) with one seed; about a minute on two cores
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
    regenerates: [table 3.5, table 3.6]
    seeds: {quick: [0], full: [0, 1, 2, 3, 4]}
    specs:
      - ball_plate_1d/ilqr.yaml
      - ball_plate_1d/pirem-ilqr-closed.yaml
      - {spec: ball_plate_1d/pilco.yaml, seeds: {full: [0, 1, 2, 3, 4]}}   # ~3 min a seed: full only
  ball_plate_2d:
    regenerates: [table 3.3, table 3.4]
    seeds: {quick: [0], full: [0, 1, 2, 3, 4]}
    specs:
      - ball_plate_2d/ilqr.yaml
