"""Moving-average de-noising and AR (BIC order, RLS coefficients) ship-motion prediction."""
