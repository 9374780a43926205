# The future regression network r (SPEC §4). Built by the regressor issue.
_target_: ego_lightning.modules.regressor.FutureRegressorModule
