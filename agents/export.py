"""Export an agent's deterministic policy to ONNX, and run such a file as a policy.

    python -m agents.export sac --onnx sac.onnx
    python -m agents.export runs/<run>/best_model.zip --onnx best.onnx
    python evaluate.py --policy sac.onnx

The graph takes raw ``QuarterCarActive-v0`` observations, shape (n, 4), or
(n, 4 + P) for an agent trained with a P-sample road preview, and
returns actions in [-1, 1], shape (n, 1): the feature map, the normalisation
statistics (if any), the network and the clipping of :class:`agents.agent.Agent`
are all inside it, so the file alone is the policy. Exporting needs ``onnx``
and torch; running it needs ``onnxruntime`` only (``pip install -e '.[onnx]'``).

An agent with a memory (:class:`agents.features.MemorySpec`) is exported with
its memory in the graph too, carried by the caller as explicit state, as an
exported recurrent network's is: inputs ``observation`` (n, 4), ``history``
(n, H, k), the last H feature vectors, oldest first, and ``previous_action``
(n, 1), the last applied action (zeros at an episode's start); outputs
``action`` (n, 1), the applied (filtered) action, which is the next
``previous_action``, and ``next_history``. The spec is in the file's metadata
(``susp_gym_memory``, written for every agent: a file without it, exported before, is a stateless known-road one);
:class:`OnnxAgent` carries the state through SB3's
``state`` argument exactly as :class:`agents.agent.Agent` does.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.features import DEFAULT_FEATURES, MemorySpec, check_observation, feature_matrix, own_columns

ONNX_NEED = "ONNX policies need onnx and onnxruntime: pip install -e '.[onnx]'"
INPUT_NAME = "observation"
OUTPUT_NAME = "action"
HISTORY_NAME = "history"
PREVIOUS_NAME = "previous_action"
NEXT_HISTORY_NAME = "next_history"
MEMORY_KEY = "susp_gym_memory"  # ONNX metadata: the MemorySpec as JSON (absent: a stateless policy)


class _PolicyGraph:
    """Builds the torch module of an agent's deterministic action (kept out of import time: torch is optional)."""

    @staticmethod
    def module(agent: Any) -> Any:
        import torch

        policy = getattr(agent.model, "policy", agent.model)
        spec = getattr(agent, "memory", None)
        preview = 0 if spec is None else spec.preview
        # Features and normalisation in float64, as Agent.transform computes them (float32 drifts on large inputs).
        matrix = torch.as_tensor(feature_matrix(agent.feature_set, preview).T, dtype=torch.float64)
        if agent.obs_rms is not None:
            mean = torch.as_tensor(agent.obs_rms.mean, dtype=torch.float64)
            scale = torch.as_tensor(1.0 / np.sqrt(agent.obs_rms.var + agent.epsilon), dtype=torch.float64)
        else:
            mean, scale = None, None
        low = torch.as_tensor(policy.action_space.low, dtype=torch.float32)
        high = torch.as_tensor(policy.action_space.high, dtype=torch.float32)
        clip_obs = agent.clip_obs

        def act(f: torch.Tensor) -> torch.Tensor:
            f = f.to(torch.float64)
            if mean is not None:
                f = torch.clamp((f - mean) * scale, -clip_obs, clip_obs)
            a = policy._predict(f.to(torch.float32), deterministic=True)
            if policy.squash_output:  # tanh-squashed in [-1, 1]: SB3's unscale_action
                a = low + 0.5 * (a + 1.0) * (high - low)
            else:
                a = torch.maximum(torch.minimum(a, high), low)
            return torch.clamp(a, -1.0, 1.0)

        class Graph(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.policy = policy

            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                f = (obs.to(torch.float64) @ matrix).to(torch.float32)  # Agent rounds to float32
                return act(f)

        class MemoryGraph(torch.nn.Module):
            # AgentMemory.observe and .apply in torch: push f, stack, act, filter.
            def __init__(self) -> None:
                super().__init__()
                self.policy = policy

            def forward(
                self, obs: torch.Tensor, history: torch.Tensor, previous: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
                f = (obs.to(torch.float64) @ matrix).to(torch.float32)
                history = torch.cat([history[:, 1:], f.unsqueeze(1)], dim=1)
                x = history.reshape(history.shape[0], -1)
                if spec.previous_action:
                    x = torch.cat([x, previous], dim=1)
                a = act(x)
                if spec.action_filter_hz is not None:
                    prev = previous.to(torch.float64)
                    a = (prev + spec.filter_gain * (a.to(torch.float64) - prev)).to(torch.float32)
                return a, history

        if spec is not None and spec.stateful:
            return MemoryGraph().eval()
        return Graph().eval()


def export_onnx(agent: Any, out: Path) -> Path:
    """Write ``agent``'s deterministic policy as an ONNX graph (raw observations in, actions out) to ``out``."""
    import torch

    spec = getattr(agent, "memory", None)
    if spec is not None and spec.residual is not None:
        raise ValueError(
            f"{getattr(agent, 'name', 'agent')} is a residual agent on {spec.residual!r}: its base law is not "
            "exported to ONNX (only the network would be); evaluate it from its policy file"
        )
    module = _PolicyGraph.module(agent)
    stateful = spec is not None and spec.stateful
    preview = 0 if spec is None else spec.preview
    example: tuple[Any, ...] = (torch.zeros((2, 4 + preview), dtype=torch.float32),)
    inputs, outputs = [INPUT_NAME], [OUTPUT_NAME]
    if stateful:
        example += (
            torch.zeros((2, spec.history, spec.n_features(agent.feature_set)), dtype=torch.float32),
            torch.zeros((2, 1), dtype=torch.float32),
        )
        inputs += [HISTORY_NAME, PREVIOUS_NAME]
        outputs += [NEXT_HISTORY_NAME]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with torch.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter, chosen because it needs only onnx (not onnxscript), warns that it is legacy;
        # the tracer warns about the distribution's argument check, a constant for a deterministic action.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            module,
            example,
            str(tmp),
            input_names=inputs,
            output_names=outputs,
            dynamic_axes={name: {0: "batch"} for name in (*inputs, *outputs)},
            dynamo=False,
        )
    if spec is not None:  # what the input is (preview, filter) and any memory: OnnxAgent checks the env against it
        import onnx

        model = onnx.load(str(tmp))
        entry = model.metadata_props.add()
        entry.key, entry.value = MEMORY_KEY, json.dumps({**spec.to_json(), "features": agent.feature_set})
        onnx.save(model, str(tmp))
    tmp.replace(out)
    return out


class OnnxAgent:
    """An exported ONNX policy with SB3's ``predict`` on raw observations (no torch needed)."""

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ValueError(f"cannot run {path}: {ONNX_NEED}") from exc
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1  # one car per call: threads cost more than they give
        options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own classes for unreadable graphs
            raise ValueError(f"{path} is not a runnable ONNX model: {exc}") from exc
        inputs = self.session.get_inputs()
        meta = self.session.get_modelmeta().custom_metadata_map
        self.memory: MemorySpec | None = None
        self.width = 4  # observation columns: the estimate, then the road preview's samples
        if MEMORY_KEY in meta:
            try:
                data = json.loads(meta[MEMORY_KEY])
                self.memory = MemorySpec.from_json(data)
                self.n_features = self.memory.n_features(str(data.get("features", DEFAULT_FEATURES)))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"{path}: metadata {MEMORY_KEY} is not an agent memory spec ({exc})") from exc
            self.width += self.memory.preview
        if self.memory is not None and self.memory.stateful:
            names = {i.name for i in inputs}
            if not {INPUT_NAME, HISTORY_NAME} <= names or not names <= {INPUT_NAME, HISTORY_NAME, PREVIOUS_NAME}:
                raise ValueError(
                    f"{path}: a policy with memory needs inputs {INPUT_NAME}, {HISTORY_NAME} "
                    f"and {PREVIOUS_NAME}, got {sorted(names)}"
                )
            self.input_names = names
            self.input_name = INPUT_NAME
        elif len(inputs) != 1 or inputs[0].shape[-1] != self.width:
            raise ValueError(f"{path}: expected one input of shape (n, {self.width}), got {[i.shape for i in inputs]}")
        else:
            self.input_name = inputs[0].name
        self.name = name or Path(path).stem

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """stable-baselines3's ``predict`` on raw observations, shape (W,) or (n, W); actions in [-1, 1].

        ``W = 4``, plus the road-preview samples the agent was trained with; an agent without a preview reads
        the first 4 columns of a wider observation.
        """
        obs = np.asarray(own_columns(observation, self.width - 4), dtype=np.float32)
        w = self.width
        if obs.shape[-1:] != (w,) or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({w},) or (n, {w}), got {obs.shape}")
        if self.memory is not None and self.memory.stateful:
            return self._predict_with_memory(obs, state, episode_start)
        action = self.session.run(None, {self.input_name: obs.reshape(-1, w)})[0]
        action = np.clip(action, -1.0, 1.0)
        return (action[0] if obs.ndim == 1 else action), state

    def with_env(self, env: Any) -> OnnxAgent:
        """Itself (residual agents are not exported); an env whose observation is not the agent's raises."""
        check_observation(self.memory or MemorySpec(), env, self.name)  # no spec: exported before, known-road
        return self

    def _predict_with_memory(self, obs: np.ndarray, state: Any, episode_start: Any) -> tuple[np.ndarray, Any]:
        """The graph's explicit state carried in an :class:`AgentMemory`, as :meth:`Agent.predict` carries it."""
        from agents.agent import start_memory

        o = obs.reshape(-1, self.width)
        memory = start_memory(self.memory, o.shape[0], self.n_features, state, episode_start)
        feeds = {INPUT_NAME: o, HISTORY_NAME: memory.history}
        if PREVIOUS_NAME in self.input_names:  # the exporter drops it when the graph does not use it
            feeds[PREVIOUS_NAME] = memory.action
        action, memory.history = self.session.run([OUTPUT_NAME, NEXT_HISTORY_NAME], feeds)
        memory.action = action.copy()
        return (action[0] if obs.ndim == 1 else action), memory

    def __repr__(self) -> str:
        return f"OnnxAgent({self.name!r})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("agent", help="a shipped agent's name or a path to a saved model")
    parser.add_argument("--onnx", type=Path, required=True, metavar="OUT.onnx", help="the ONNX file to write")
    parser.add_argument(
        "--trust-model",
        action="store_true",
        help="allow stable-baselines3's full loading, which runs code from the model's files",
    )
    args = parser.parse_args(argv)
    from agents.agent import load_agent

    if args.onnx.suffix != ".onnx":
        parser.error(f"--onnx must name a .onnx file, got {args.onnx}")
    if args.onnx.is_dir():
        parser.error(f"--onnx {args.onnx} is a directory")
    try:
        import onnx  # noqa: F401  (torch's exporter needs it)

        agent = load_agent(args.agent, trust=args.trust_model)
    except ImportError:
        parser.error(ONNX_NEED)
    except (ValueError, FileNotFoundError) as exc:
        parser.error(str(exc))
    if isinstance(agent, OnnxAgent):
        parser.error(f"{args.agent} is already an ONNX model")
    try:
        export_onnx(agent, args.onnx)
    except ValueError as exc:  # an agent the graph cannot hold (a residual agent's base law)
        parser.error(str(exc))
    print(f"wrote {args.onnx}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
