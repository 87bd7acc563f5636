# The paper's predictor (moving average + AR, BIC order, RLS) instead of the default direct Wiener predictor:
# mpmpc-sim --params config/examples/paper_predictor.yaml (docs/predictor.md)
/**:
  ros__parameters:
    predictor: {method: ar}
