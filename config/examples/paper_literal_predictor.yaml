# The paper's predictor settings taken literally (II.B: m = 1, N = 50, W = 5), on the `ar` chain.
# docs/modelling.md measures them: mpmpc-sim --seed 0 --params config/examples/paper_literal_predictor.yaml
/**:
  ros__parameters:
    predictor:
      method: ar
      lag_spacing: 1
      data_window: 50
      filter_window: 5
