# At scale: 100 seeds x 60 s of sim-velocity (about 600,000 MPC steps), one setting.
#   pbdr sweep --sweep diagrams/sweeps/sim-velocity-100x60.yaml --local-cluster --workers 2 --out DIR
#   pbdr sweep --sweep diagrams/sweeps/sim-velocity-100x60.yaml --scheduler tcp://HOST:8786 --out DIR
scenario: sim-velocity
duration_s: 60.0
seeds: {first: 1000, count: 100}
settings:
  - name: nominal
    set: []
