"""Estimators: ``fit(data: IOData, config: IdentifyConfig) -> Model`` for every structure."""
