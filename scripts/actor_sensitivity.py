"""What a trained actor follows: the mean absolute derivative of its beam action's mean with respect
to each input feature, over the inputs it meets on evaluation episodes (acting deterministically).

An actor that aims at its beliefs moves its beam about 1 rad per rad of the belief mean of the
adversary it holds: the action that centres adversary i is wrap(mean_i - phi), the i-th feature itself
in the relative encoding. A value near 0 for every belief mean is an actor that ignores its filters.
Each feature's std over the inputs met is listed too: a derivative times it is the beam's move per
std of that input (a circular variance varies by about 3e-4, a belief mean by radians).

    python scripts/actor_sensitivity.py paper_2v2 --runs results/ablation_5000/paper_2v2/paper_input_normalization
"""
import numpy as np
import torch

from jam_agent.checkpoint import load_policy, read_metadata
from jam_agent.team import JammerTeam
from jam_sim.config import load_scenario
from jam_sim.world import BatchedWorld
from jam_training.evaluation.evaluate import evaluation_seed
from run_measures import measure_or_exit, parser, save_json

_SLOT_FEATURES = {"paper": ("mean", "var"), "wrapped": ("mean", "var"), "relative": ("mean - phi", "var"),
                  "cossin": ("cos mean", "sin mean", "var")}


def input_names(actor, num_adversaries: int, observation: str = "belief") -> list[str]:
    """One name per input feature, in the order ObservationBuilder builds them (slot i: the i-th
    adversary in the jammer's own order)."""
    slots = range(1, num_adversaries + 1)
    if observation == "raw":
        names = ["phi", *(f"bearing {i}" for i in slots)]
    else:
        names = ["phi", *(f"{name} {i}" for i in slots for name in _SLOT_FEATURES[actor.encoding])]
        if actor.belief_velocity:
            names += [f"mean change {i}" for i in slots]
    names += [f"index {w}" for w in range(actor.index_size)]
    if len(names) != actor.input_dim:
        raise ValueError(f"named {len(names)} input features, the actor has {actor.input_dim}")
    return names


def derivatives(actor, inputs: np.ndarray) -> np.ndarray:
    """inputs (..., D) -> (D,): mean over the inputs of |d action mean / d feature|."""
    x = torch.from_numpy(np.ascontiguousarray(inputs, dtype=np.float32).reshape(-1, actor.input_dim))
    x.requires_grad_(True)
    mean, _ = actor(x)
    (grad,) = torch.autograd.grad(mean.sum(), x)  # each row's mean depends on its own row only
    return grad.abs().mean(0).numpy().astype(float)


def visited_inputs(cfg, actor, seeds, observation: str = "belief") -> np.ndarray:
    """The actor's inputs (steps, environments, jammers, D) on the episodes ``seeds``, acting
    deterministically as `jam eval --strategy mappo_det` does."""
    world = BatchedWorld(cfg, len(seeds))
    team = JammerTeam(cfg, actor, len(seeds), deterministic=True, observation=observation)
    bearings = world.reset(seeds)
    team.reset(seeds)
    inputs = []
    for _ in range(cfg.world.episode_steps):
        decision = team.decide(bearings, world.beams.copy())
        inputs.append(decision.inputs)
        bearings = world.step(decision.actions).bearings
    return np.stack(inputs)


def measure(scenario: str, noise, policies: dict, episodes: int) -> dict:
    """Each training seed k's policy (``policies``: {k: policy file}) on its evaluation seed set k:
    per jammer, the derivative of its action mean by each input feature; and each feature's std
    over the inputs met (to read a derivative per std of the input)."""
    cfg = load_scenario(scenario, {} if noise is None else {"sensing.bearing_noise_std": noise})
    out = {"scenario": scenario, "bearing_noise_std": cfg.sensing.bearing_noise_std, "episodes_per_seed": episodes,
           "seeds": {}}
    for k, path in policies.items():
        observation = read_metadata(path)["observation"]  # raw: the no-particle-filter baseline
        actor = load_policy(path, cfg, observation).actor
        x = visited_inputs(cfg, actor, [evaluation_seed(k, e) for e in range(episodes)], observation)
        row = {"policy": str(path), "features": input_names(actor, cfg.num_adversaries, observation),
               "derivative_per_jammer": [derivatives(actor, x[:, :, w]).tolist() for w in range(x.shape[2])],
               "input_std": x.reshape(-1, actor.input_dim).std(0).astype(float).tolist()}
        if actor.norm is not None:
            row["normalizer_scale"] = (1.0 / actor.norm.std.detach().numpy()).astype(float).tolist()
        out["seeds"][k] = row
    return out


def table(result: dict) -> str:
    runs = result["seeds"]
    columns = [(k, w) for k, r in runs.items() for w in range(len(r["derivative_per_jammer"]))]
    lines = ["| input | " + " | ".join(f"seed {k} jammer {w}" for k, w in columns) + " | input std (seed-mean) |",
             "|---" * (len(columns) + 2) + "|"]
    for i, name in enumerate(next(iter(runs.values()))["features"]):
        cells = [f"{runs[k]['derivative_per_jammer'][w][i]:.3f}" for k, w in columns]
        cells.append(f"{np.mean([r['input_std'][i] for r in runs.values()]):.3g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    a = parser(__doc__.splitlines()[0], episodes=10).parse_args()
    policies, result = measure_or_exit("actor_sensitivity", measure, a, a.episodes)
    print(f"{a.runs}: {a.scenario}, p_m {result['bearing_noise_std']}, {len(policies)} seeds x {a.episodes} "
          "evaluation episodes; mean |d beam action mean / d input| (rad per unit of the input)")
    print(table(result))
    save_json(a.json, result)


if __name__ == "__main__":
    main()
