"""`motionpred.stream.StreamingPredictor`: the streaming predictor under the name users look for;
it lives in motionpred/deploy/stream.py with the exporter it reads."""

from motionpred.deploy.stream import StreamingPredictor, joint_map_by_name

__all__ = ["StreamingPredictor", "joint_map_by_name"]
