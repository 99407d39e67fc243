"""The learned policy (installed as ``pedibench.learned``): training env, PPO, numpy inference, ONNX import."""
