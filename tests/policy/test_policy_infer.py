"""Policy: loading, metadata, normalisation, episode history, sessions, validation errors."""

import numpy as np
import pytest
import torch

from futureduet.data.normalization import Normalizer
from futureduet.policy import Policy
from futureduet.policy.preprocessing import preprocess_images
from futureduet.policy.spec import MAX_PROMPT_CHARS, fake_policy_observation
from futureduet.policy.validation import NonFiniteActionsError, ObservationError


def test_metadata_describes_inputs_and_actions(tiny_policy):
    cfg = tiny_policy.config
    md = tiny_policy.metadata
    assert md["action_shape"] == [cfg.horizon, cfg.action_dim]
    assert md["replan_steps"] == cfg.replan_steps
    assert md["config_name"] == "tiny"
    spec = md["input_spec"]
    assert spec["observation/image"] == {"shape": [*cfg.main_image_size, 3], "dtype": "uint8"}
    assert spec["observation/wrist_image"] == {"shape": [*cfg.wrist.image_size, 3], "dtype": "uint8"}
    assert spec["observation/state"] == {"shape": [cfg.state_dim], "dtype": "float32"}
    assert spec["prompt"]["dtype"] == "str"
    assert md["camera_keys"]["observation/image"] == cfg.main_camera_key


def test_infer_equals_unnormalised_model_output(tiny_policy):
    """The policy applies the training preprocessing + normalisation around sample_actions."""
    policy = tiny_policy.new_session(seed=3)
    cfg = policy.config
    obs = fake_policy_observation(cfg, seed=1)
    out = policy.infer(obs)["actions"]
    assert out.shape == (cfg.horizon, cfg.action_dim) and out.dtype == np.float32

    norm = Normalizer.from_dict(policy._s.normalizer.to_dict())
    embeds, mask = policy._s.prompts.get(obs["prompt"])
    wrist = preprocess_images(obs["observation/wrist_image"], cfg.wrist.image_size)
    model_obs = {
        "main_images": preprocess_images(obs["observation/image"], cfg.main_image_size)[None],
        "wrist_images": wrist[None, None, None].expand(1, 1, cfg.wrist.history, *wrist.shape),  # edge-padded
        "state": torch.from_numpy(norm.normalize("state", obs["observation/state"]).astype(np.float32))[None],
        "text_embeds": embeds[None],
        "text_mask": mask[None],
    }
    noise = torch.randn((1, cfg.horizon, cfg.action_dim), generator=torch.Generator().manual_seed(3))
    ref = policy._s.model.sample_actions(model_obs, num_steps=cfg.num_inference_steps, noise=noise)[0].numpy()
    np.testing.assert_allclose(out, norm.unnormalize("action", ref), rtol=1e-5, atol=1e-5)


def test_reset_makes_episodes_reproducible(tiny_policy):
    policy = tiny_policy.new_session(seed=0)
    seq = [fake_policy_observation(policy.config, seed=s) for s in range(3)]
    first = [policy.infer(o)["actions"] for o in seq]
    policy.reset()
    second = [policy.infer(o)["actions"] for o in seq]
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


def test_history_holds_last_frames_oldest_first(tiny_policy):
    policy = tiny_policy.new_session()
    cfg = policy.config
    frames = []
    n = (cfg.wrist.history - 1) * cfg.wrist.history_stride + 3  # past the first full history
    for s in range(n):
        obs = fake_policy_observation(cfg, seed=10 + s)
        frames.append(preprocess_images(obs["observation/wrist_image"], cfg.wrist.image_size))
        policy.observe(obs)
        stack = policy._history.wrist_stack()  # (V, T, 3, h, w)
        assert stack.shape == (1, cfg.wrist.history, 3, *cfg.wrist.image_size)
        stride, newest = cfg.wrist.history_stride, len(frames) - 1  # every stride-th step back
        want = [frames[max(0, newest - (cfg.wrist.history - 1 - k) * stride)] for k in range(cfg.wrist.history)]
        torch.testing.assert_close(stack[0], torch.stack(want))
    assert policy.episode_steps == n
    policy.reset()
    assert policy.episode_steps == 0


def test_new_prompt_starts_new_episode_and_prompts_are_cached(tiny_policy):
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config, prompt="open the drawer")
    policy.observe(obs)
    policy.observe(obs)
    assert policy.episode_steps == 2
    policy.infer({**obs, "prompt": "close the drawer"})
    assert policy.episode_steps == 1
    cache = policy._s.prompts
    before = len(cache._cache)
    policy.infer({**obs, "prompt": "close the drawer"})
    assert len(cache._cache) == before


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda o: o.pop("observation/image"), ["observation/image", "missing"]),
        (
            lambda o: o.update({"observation/image": np.zeros((32, 32, 3), np.uint8)}),
            ["[64, 64, 3]", "[32, 32, 3]"],
        ),
        (
            lambda o: o.update({"observation/wrist_image": np.zeros((64, 64, 3), np.float32)}),
            ["uint8", "float32"],
        ),
        (lambda o: o.update({"observation/state": np.array([0, 1, np.nan, 0], np.float32)}), ["non-finite"]),
        (lambda o: o.update({"observation/state": [0.0, 1.0, 2.0, 3.0]}), ["observation/state", "numpy"]),
        (lambda o: o.update({"prompt": 3}), ["prompt", "string"]),
    ],
)
def test_bad_observations_name_key_and_shapes(tiny_policy, change, words):
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config)
    change(obs)
    with pytest.raises(ObservationError) as e:
        policy.infer(obs)
    for w in words:
        assert w in str(e.value)


def test_float64_state_is_accepted(tiny_policy):
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config)
    obs["observation/state"] = obs["observation/state"].astype(np.float64)
    assert policy.infer(obs)["actions"].dtype == np.float32


def test_control_keys_work_in_process_too(tiny_policy):
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config)
    assert policy.infer({**obs, "control/observe_only": True}) == {"observed": True}
    policy.infer(obs)
    assert policy.episode_steps == 2
    policy.infer({**obs, "control/reset": True})
    assert policy.episode_steps == 1


def test_state_whose_normalised_value_overflows_is_refused_and_not_recorded(tiny_policy):
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config)
    obs["observation/state"] = np.array([3e38, 0.6, 0.2, 0.5], np.float32)  # finite; / std 0.5 is inf
    with pytest.raises(ObservationError, match=r"observation/state: normalised value is not finite at index \[0\]"):
        policy.infer(obs)
    assert policy.episode_steps == 0


def test_non_finite_chunk_is_never_returned(tiny_policy):
    # A finite, normalisable state far outside the data overflows inside the model (all-NaN chunk).
    policy = tiny_policy.new_session()
    obs = fake_policy_observation(policy.config)
    obs["observation/state"] = np.array([1e25, 0.6, 0.2, 0.5], np.float32)
    with pytest.raises(NonFiniteActionsError, match="non-finite action"):
        policy.infer(obs)
    assert np.isfinite(policy.infer(fake_policy_observation(policy.config))["actions"]).all()


def test_prompt_longer_than_the_limit_is_refused(tiny_policy):
    policy = tiny_policy.new_session()
    limit = policy.input_spec["prompt"]["max_chars"]
    assert limit == MAX_PROMPT_CHARS
    obs = fake_policy_observation(policy.config, prompt="x" * limit)
    assert policy.infer(obs)["actions"].shape == (policy.config.horizon, policy.config.action_dim)
    with pytest.raises(ObservationError, match=f"prompt: {limit + 1} characters; the limit is {limit}"):
        policy.infer({**obs, "prompt": "x" * (limit + 1)})


def test_any_image_size_refuses_empty_images(tiny_policy, text_encoder):
    cfg = tiny_policy.config
    policy = Policy.from_model(tiny_policy.model, cfg, tiny_policy._s.normalizer.to_dict(),
                               text_encoder=text_encoder, device="cpu", any_image_size=True, max_prompt_chars=50)
    assert policy.input_spec["prompt"]["max_chars"] == 50
    obs = fake_policy_observation(cfg)
    obs["observation/image"] = np.zeros((40, 90, 3), np.uint8)  # any size >= 1 is resized
    assert policy.infer(obs)["actions"].shape == (cfg.horizon, cfg.action_dim)
    for shape in [(0, 0, 3), (0, 64, 3), (64, 0, 3)]:
        with pytest.raises(ObservationError, match=r"observation/image: expected shape \[>=1, >=1, 3\]"):
            policy.infer({**obs, "observation/image": np.zeros(shape, np.uint8)})


@pytest.mark.slow  # inductor compiles the Euler step on the first infer: about a minute on 2 cores
def test_compiled_policy_agrees_with_eager(tiny_checkpoint, text_encoder):
    """`Policy(compile=True)` (serve --compile) returns what the eager policy returns, within the
    compiler's rounding, over several re-plans of one episode; the metadata says it is compiled."""
    eager = Policy.from_pretrained(tiny_checkpoint, text_encoder=text_encoder, device="cpu", seed=5)
    compiled = Policy.from_pretrained(tiny_checkpoint, text_encoder=text_encoder, device="cpu", seed=5, compile=True)
    assert compiled.metadata["compiled_sampling"] is True and eager.metadata["compiled_sampling"] is False
    for step in range(3):
        obs = fake_policy_observation(eager.config, seed=step)
        a, b = eager.infer(obs)["actions"], compiled.infer(obs)["actions"]
        assert b.shape == a.shape and np.isfinite(b).all()
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4)
