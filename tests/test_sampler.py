import math

import numpy as np
import pytest

from model.diffusion import (
    DDIMSolver,
    DPMSolverPP,
    SamplingTask,
    SpatialGuidance,
    classifier_free_guidance,
    cosine_alphas_cumprod,
    joint_positions,
    sample,
)
from model.diffusion.guidance import (
    Controlled,
    PlantedFeet,
    Reach,
    reach_chains,
    separation_loss_and_grad,
    smooth_in_time,
)
from model.features import foot_contacts
from model.skeleton import FOOT_JOINTS, JOINT_INDEX, PARENTS

B, T, D = 4, 40, 262


def feature_stats():
    """Normalisation stats shaped like a corpus's: positions with metre-scale spread, pelvis at 0.9 m."""
    mean, std = np.zeros(D), np.ones(D)
    mean[:66] = np.tile([0.0, 0.9, 0.0], 22)
    std[:66] = np.tile([0.8, 0.3, 0.8], 22)
    return mean, std


def smooth_gaussian_denoiser(frames=T, length_scale=6.0):
    """Exact x0 = E[x0 | x_t] for data x0 ~ N(0, C) in normalised space, C an RBF kernel over frames
    (independent feature dims): a denoiser that produces smooth motions and knows no targets."""
    f = np.arange(frames)
    cov = np.exp(-0.5 * ((f[:, None] - f[None]) / length_scale) ** 2) + 1e-4 * np.eye(frames)
    evals, evecs = np.linalg.eigh(cov)
    alphas_cumprod = DDIMSolver().alphas_cumprod

    def denoise(x_t, t):
        a = alphas_cumprod[t[0]]
        gain = np.sqrt(a) * evals / (a * evals + 1.0 - a)
        return np.matmul((evecs * gain) @ evecs.T, x_t).astype(np.float32)

    return denoise


def test_cosine_schedule():
    alphas_cumprod = cosine_alphas_cumprod(1000)
    assert alphas_cumprod.shape == (1000,)
    assert np.all(np.diff(alphas_cumprod) < 0)
    assert alphas_cumprod[0] > 0.9999 and alphas_cumprod[999] < 1e-6
    # Away from the clipped end the product of the betas telescopes back to the closed form.
    f = lambda t: math.cos((t / 1000 + 0.008) / 1.008 * math.pi / 2) ** 2
    for t in (0, 100, 500, 900):
        assert alphas_cumprod[t] == pytest.approx(f(t + 1) / f(0), rel=1e-9)
    betas = 1.0 - alphas_cumprod[1:] / alphas_cumprod[:-1]
    assert betas.max() == pytest.approx(0.999)


def test_timesteps_are_evenly_spaced_and_descending():
    solver = DDIMSolver()
    assert list(solver.timesteps(50)) == list(range(980, -1, -20))
    assert list(solver.timesteps(10)) == list(range(900, -1, -100))
    with pytest.raises(ValueError, match="num_steps"):
        solver.timesteps(0)


def test_ddim_step_matches_direct_formula():
    solver = DDIMSolver()
    rng = np.random.default_rng(0)
    x0, x_t = rng.normal(size=(2, B, T, D)).astype(np.float32)
    ac = cosine_alphas_cumprod(1000)
    for t, t_prev in ((980, 960), (500, 480), (20, 0)):
        eps = (x_t - np.sqrt(ac[t]) * x0) / np.sqrt(1 - ac[t])
        expected = np.sqrt(ac[t_prev]) * x0 + np.sqrt(1 - ac[t_prev]) * eps
        out = solver.step(x0, t, t_prev, x_t)
        np.testing.assert_allclose(out.prev_sample, expected, rtol=1e-5, atol=1e-5)
        assert out.prev_sample.dtype == np.float32 and out.state is None
    # The last step goes to alpha_bar = 1: exactly the predicted x0.
    np.testing.assert_array_equal(solver.step(x0, 0, -1, x_t).prev_sample, x0)


def test_perfect_denoiser_stays_on_the_forward_process_and_ends_at_x0():
    rng = np.random.default_rng(1)
    true_x0 = rng.normal(size=(B, T, D)).astype(np.float32)
    solver = DDIMSolver()
    seen = []

    def oracle(x_t, t):
        seen.append((int(t[0]), x_t))
        return true_x0

    out = sample(oracle, (B, T, D), np.random.default_rng(2), steps=25, guidance_scale=1.0, solver=solver)
    np.testing.assert_array_equal(out, true_x0)
    # With the true x0 the implied noise is the same at every step, so each x_t is add_noise(x0, eps, t).
    eps = solver.predicted_noise(true_x0, seen[0][0], seen[0][1])
    for t, x_t in seen:
        expected = solver.add_noise(true_x0, eps, np.full(B, t))
        np.testing.assert_allclose(x_t, expected, atol=2e-4)
    last = solver.step(true_x0, seen[-1][0], -1, seen[-1][1]).prev_sample
    np.testing.assert_allclose(last, true_x0, atol=1e-6)


def test_add_noise_uses_each_samples_timestep():
    solver = DDIMSolver()
    x0, noise = np.random.default_rng(3).normal(size=(2, 3, T, D))
    t = np.array([0, 400, 999])
    out = solver.add_noise(x0, noise, t)
    for i, ti in enumerate(t):
        a = solver.alphas_cumprod[ti]
        np.testing.assert_allclose(out[i], np.sqrt(a) * x0[i] + np.sqrt(1 - a) * noise[i])


def test_classifier_free_guidance_formula_and_pairing():
    rng = np.random.default_rng(4)
    cond, uncond = rng.normal(size=(2, B, T, D))
    np.testing.assert_allclose(classifier_free_guidance(cond, uncond), cond + 2.5 * (cond - uncond))
    np.testing.assert_allclose(classifier_free_guidance(cond, uncond, 1.0), cond)
    np.testing.assert_allclose(classifier_free_guidance(cond, uncond, 0.0), uncond)

    # A caller returning (cond, uncond) gets the same result as one that combines them itself.
    denoise = smooth_gaussian_denoiser()
    pair = lambda x, t: (denoise(x, t), 0.5 * denoise(x, t))
    combined = lambda x, t: classifier_free_guidance(*pair(x, t), 3.5)
    a = sample(pair, (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=3.5)
    b = sample(combined, (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=1.0)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError):
        sample(combined, (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=3.5)


def test_partner_guidance_extrapolates_the_interaction_module_from_the_person_alone():
    from model.inference import GENERATION_MODULE, INTERACTION_MODULE, ModelCall, partner_guided

    rng = np.random.default_rng(6)
    feeds = {
        "x_t": rng.normal(size=(2, T, D)),
        "t": np.array([500, 500]),
        "text": rng.normal(size=(2, 8)),
        "valid": np.ones((2, T), bool),
    }
    first = ModelCall(GENERATION_MODULE, feeds)
    second = ModelCall(
        INTERACTION_MODULE, {**feeds, "cond": rng.normal(size=(2, 1, T, D)), "cond_valid": np.ones((2, 1, T), bool)}
    )
    one_row = second.with_step(feeds["x_t"][:1], feeds["t"][:1], guided=False)
    seen = []

    def run(calls):  # each module predicts a constant of its own, the interaction module's per row
        seen.append([call.module for call in calls])
        outputs = {
            GENERATION_MODULE: (np.full((1, T, D), 1.0), np.full((1, T, D), 2.0)),
            INTERACTION_MODULE: (np.full((1, T, D), 5.0), np.full((1, T, D), 4.0)),
        }
        return [outputs[call.module] if call.rows == 2 else outputs[call.module][0] for call in calls]

    alone, (cond, uncond), single = partner_guided(run, [first, second, one_row], 3.0)
    assert seen == [[GENERATION_MODULE, INTERACTION_MODULE, INTERACTION_MODULE, GENERATION_MODULE, GENERATION_MODULE]]
    np.testing.assert_allclose(alone[0], 1.0)  # the generation module's own call is left as it is
    np.testing.assert_allclose(cond, 1.0 + 3.0 * (5.0 - 1.0))  # each row from the same row of the person alone
    np.testing.assert_allclose(uncond, 2.0 + 3.0 * (4.0 - 2.0))
    np.testing.assert_allclose(single, 1.0 + 3.0 * (5.0 - 1.0))  # a 1-row call from the 1-row call alone
    seen.clear()
    assert partner_guided(run, [second], 1.0)[0][0][0, 0, 0] == 5.0 and seen == [[INTERACTION_MODULE]]
    # With intervals, a call at a timestep outside them is the interaction module's own, with no call added.
    late = second.with_step(feeds["x_t"][:1], np.array([100]), guided=False)
    seen.clear()
    kept, guided = partner_guided(run, [one_row, late], 3.0, ((0, 199), (900, 999)))
    assert seen == [[INTERACTION_MODULE, INTERACTION_MODULE, GENERATION_MODULE]]
    np.testing.assert_allclose(kept, 5.0)  # t = 500
    np.testing.assert_allclose(guided, 1.0 + 3.0 * (5.0 - 1.0))  # t = 100
    seen.clear()
    assert partner_guided(run, [one_row], 3.0, ((0, 199),))[0][0, 0, 0] == 5.0 and seen == [[INTERACTION_MODULE]]


def test_a_guidance_interval_guides_only_its_timesteps():
    denoise = smooth_gaussian_denoiser()
    pair = lambda x, t: (denoise(x, t), 0.5 * denoise(x, t))
    task = SamplingTask((B, T, D), np.random.default_rng(5), steps=10, guidance_scale=3.5, guidance_interval=(300, 800))
    guided = []
    while not task.done:
        guided.append(task.guided)
        x_t, t = task.model_input()
        task.advance(pair(x_t, t) if task.guided else denoise(x_t, t))  # one row where it is not guided
    assert guided == [300 <= t <= 800 for t in task.timesteps] and 0 < sum(guided) < len(guided)

    # Outside the interval the conditional prediction is used alone, whatever else the caller returns.
    def guided_in(low, high):
        def combined(x, t):
            return classifier_free_guidance(*pair(x, t), 3.5) if low <= t[0] <= high else denoise(x, t)

        return combined

    a = sample(pair, (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=3.5, guidance_interval=(300, 800))
    b = sample(guided_in(300, 800), (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=1.0)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    assert np.abs(a - sample(pair, (B, T, D), np.random.default_rng(5), steps=10, guidance_scale=3.5)).max() > 1e-3
    assert not SamplingTask((B, T, D), np.random.default_rng(5), guidance_scale=1.0).guided  # nothing to guide


def test_sampling_is_deterministic_for_a_seed():
    denoise = smooth_gaussian_denoiser()
    run = lambda seed: sample(denoise, (B, T, D), np.random.default_rng(seed), steps=10, guidance_scale=1.0)
    a, b, c = run(7), run(7), run(8)
    assert a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def random_targets(rng, mean, std):
    """Targets for the pelvis, a foot and a wrist at 3 random frames each, drawn from the data spread."""
    targets, mask = np.zeros((B, T, 22, 3)), np.zeros((B, T, 22), bool)
    pos_mean, pos_std = mean[:66].reshape(22, 3), std[:66].reshape(22, 3)
    for b in range(B):
        for joint in (0, 11, 20):
            frames = rng.choice(T, 3, replace=False)
            mask[b, frames, joint] = True
            targets[b, frames, joint] = pos_mean[joint] + rng.normal(size=(3, 3)) * pos_std[joint]
    return targets, mask


def target_error(x0, mean, std, targets, mask):
    return np.linalg.norm(joint_positions(x0, mean, std) - targets, axis=-1)[mask].mean()


def test_explicit_guidance_reduces_target_error():
    mean, std = feature_stats()
    targets, mask = random_targets(np.random.default_rng(9), mean, std)
    denoise = smooth_gaussian_denoiser()
    run = lambda guidance: sample(denoise, (B, T, D), np.random.default_rng(10), 50, 1.0, guidance)
    free = target_error(run(None), mean, std, targets, mask)
    guided_x0 = run(SpatialGuidance(mean, std, targets, mask))
    guided = target_error(guided_x0, mean, std, targets, mask)
    assert free > 0.5
    assert guided < free / 20
    # The network's smoothing spreads the correction over neighbouring frames instead of a lone spike:
    # the frame next to a controlled one moved most of the way too.
    free_x0 = run(None)
    b, f, j = np.argwhere(mask[:, 1:-1])[0] + [0, 1, 0]
    moved = lambda x: joint_positions(x, mean, std)[b, f + 1, j] - joint_positions(free_x0, mean, std)[b, f + 1, j]
    pulled = joint_positions(guided_x0, mean, std)[b, f, j] - joint_positions(free_x0, mean, std)[b, f, j]
    assert np.dot(moved(guided_x0), pulled) > 0.5 * np.dot(pulled, pulled)


def finite_difference(loss_fn, z, dims, h=1e-6):
    grads = []
    for idx in dims:
        step = np.zeros_like(z)
        step[idx] = h
        grads.append((loss_fn(z + step) - loss_fn(z - step)).sum() / (2 * h))
    return np.array(grads)


def test_target_gradient_matches_finite_differences():
    rng = np.random.default_rng(11)
    mean, std = feature_stats()
    targets, mask = random_targets(rng, mean, std)
    z = rng.normal(size=(B, T, D))
    loss = lambda z: Controlled.of(targets, mask).target_loss_and_grad(joint_positions(z, mean, std))[0]
    # Chain rule through p = z * std + mean: dL/dz = std * dL/dp on the position dims, zero elsewhere.
    grad_p = Controlled.of(targets, mask).target_loss_and_grad(joint_positions(z, mean, std))[1]
    grad_z = np.zeros_like(z)
    grad_z[..., :66] = grad_p.reshape(B, T, 66) * std[:66]
    b, f, j = np.argwhere(mask)[0]
    uncontrolled_joint, other_feature = 5, 100
    dims = [(b, f, 3 * j + k) for k in range(3)] + [(b, f, 3 * uncontrolled_joint), (b, f, other_feature)]
    np.testing.assert_allclose(finite_difference(loss, z, dims), [grad_z[d] for d in dims], atol=1e-5)
    assert np.count_nonzero(grad_z) == 3 * mask.sum()


def test_separation_gradient_matches_finite_differences():
    rng = np.random.default_rng(12)
    mean, std = feature_stats()
    z = rng.normal(size=(B, T, D)) * 0.1
    others = joint_positions(z, mean, std)[:, None, :, 0, [0, 2]] + rng.uniform(-0.2, 0.2, size=(B, 2, T, 2))
    loss = lambda z: separation_loss_and_grad(joint_positions(z, mean, std), others, 0.3)[0]
    grad_p = separation_loss_and_grad(joint_positions(z, mean, std), others, 0.3)[1]
    assert np.count_nonzero(grad_p[..., 1:, :]) == 0 and np.count_nonzero(grad_p[..., 0, 1]) == 0
    dims = [(b, f, k) for b, f in ((0, 3), (1, 17), (3, 39)) for k in (0, 1, 2)]
    expected = [grad_p[b, f, 0, k] * std[k] for b, f, k in dims]
    np.testing.assert_allclose(finite_difference(loss, z, dims), expected, atol=1e-5)
    assert np.abs(expected).max() > 0.1


def test_separation_pushes_the_root_away_from_other_persons():
    mean, std = feature_stats()
    denoise = smooth_gaussian_denoiser()
    run = lambda guidance: sample(denoise, (B, T, D), np.random.default_rng(13), 50, 1.0, guidance)
    root_xz = lambda x: joint_positions(x, mean, std)[:, None, :, 0, [0, 2]]
    free = run(None)
    others = root_xz(free) + 0.05  # another person walking 7 cm from where this one would go
    guided = run(SpatialGuidance(mean, std, other_roots_xz=others, radius=0.3))
    free_dist = np.linalg.norm(root_xz(free) - others, axis=-1)
    guided_dist = np.linalg.norm(root_xz(guided) - others, axis=-1)
    assert free_dist.max() < 0.1
    assert guided_dist.min() > 0.25 and (guided_dist < 0.3).mean() < 0.1


@pytest.mark.parametrize("carry_body", [True, False])
def test_carry_body_moves_the_whole_body_with_the_pelvis(carry_body):
    mean, std = feature_stats()
    x0 = np.random.default_rng(14).normal(size=(B, T, D)).astype(np.float32)
    before = joint_positions(x0, mean, std)
    others = before[:, None, :, 0, [0, 2]] + 0.05
    guidance = SpatialGuidance(mean, std, other_roots_xz=others, carry_body=carry_body)
    after = joint_positions(guidance(x0, 0.1), mean, std)
    assert np.abs(after[..., 0, [0, 2]] - before[..., 0, [0, 2]]).max() > 0.1
    relative = lambda p: p[..., 1:, :] - p[..., :1, :]
    offsets_kept = np.allclose(relative(after), relative(before), atol=1e-5)
    assert offsets_kept == carry_body


def test_huber_target_loss_gradient_and_landing():
    rng = np.random.default_rng(15)
    mean, std = feature_stats()
    targets, mask = random_targets(rng, mean, std)
    positions = joint_positions(rng.normal(size=(B, T, D)), mean, std)
    delta = 0.05
    b, f, j = np.argwhere(mask)[0]
    positions[b, f, j] = targets[b, f, j] + [0.02, -0.01, 0.01]  # one joint within delta of its target
    loss_fn = lambda p: Controlled.of(targets, mask).target_loss_and_grad(p, delta)[0]
    grad = Controlled.of(targets, mask).target_loss_and_grad(positions, delta)[1]
    for index in [(b, f, j, k) for k in range(3)] + [tuple(np.argwhere(mask)[1]) + (0,)]:
        step = np.zeros_like(positions)
        step[index] = 1e-6
        central = (loss_fn(positions + step) - loss_fn(positions - step)).sum() / 2e-6
        assert central == pytest.approx(grad[index], abs=1e-5)
    # Within delta a descent step of delta lands on the target; farther out the step is delta long.
    moved = positions - delta * grad
    np.testing.assert_allclose(moved[b, f, j], targets[b, f, j], atol=1e-9)
    far = np.linalg.norm(positions - targets, axis=-1) > delta
    np.testing.assert_allclose(np.linalg.norm(delta * grad, axis=-1)[mask & far], delta)


def standing_person(frames=T):
    """(1, T, 22, 3) a person standing still at the origin (the rest pose, feet on the floor)."""
    from model.skeleton import STANDARD_OFFSETS

    rest = np.zeros((22, 3))
    for joint in range(1, 22):
        rest[joint] = rest[PARENTS[joint]] + STANDARD_OFFSETS[joint]
    rest[:, 1] -= rest[:, 1].min() - 0.03
    return np.repeat(rest[None, None], frames, axis=1)


def test_reach_chains_follow_the_skeleton():
    bases, bones = reach_chains(2)
    wrist, elbow, shoulder = (JOINT_INDEX[n] for n in ("right_wrist", "right_elbow", "right_shoulder"))
    assert bases[wrist] == shoulder and np.flatnonzero(bones[wrist]).tolist() == [elbow - 1, wrist - 1]
    assert bases[JOINT_INDEX["left_hip"]] == 0 and bones[JOINT_INDEX["left_hip"]].sum() == 1


def test_reach_moves_the_body_only_for_targets_out_of_reach():
    positions = standing_person()
    wrist = JOINT_INDEX["right_wrist"]
    mask = np.zeros(positions.shape[:-1], bool)
    mask[0, 20, wrist] = True
    near, far = positions.copy(), positions.copy()
    near[0, 20, wrist] = positions[0, 20, JOINT_INDEX["right_shoulder"]] + [0.0, -0.1, 0.3]  # the arm alone
    far[0, 20, wrist] += [0.0, 0.0, 1.5]  # 1.5 m ahead: the person must step forward
    assert Reach.of(Controlled.of(near, mask)).loss_and_grad(positions)[0][0] == 0
    loss, grad = Reach.of(Controlled.of(far, mask)).loss_and_grad(positions)
    assert loss[0] > 0.5
    assert np.count_nonzero(grad) == 2 and np.count_nonzero(grad[0, 20, 0, [0, 2]]) == 2
    assert grad[0, 20, 0, 2] < 0  # descent moves the pelvis toward +Z, toward the target


def test_smooth_in_time_interpolates_the_moves():
    move = np.zeros((1, T, 1, 1))
    active = np.zeros((1, T, 1), bool)
    move[0, 20, 0, 0], active[0, 20, 0] = 1.0, True
    local = smooth_in_time(move, active, sigma=4.0)[0, :, 0, 0]
    shifted = smooth_in_time(move, active, sigma=4.0, constant=1.0)[0, :, 0, 0]
    assert local[20] == pytest.approx(1.0, abs=0.02) and shifted[20] == pytest.approx(1.0, abs=0.02)
    assert local[0] < 1e-3 and local[16] > 0.5  # a local bump
    assert shifted[0] == pytest.approx(0.5, abs=0.02)  # half the clip's shift far away
    assert np.all(np.diff(local[:21]) >= 0) and np.all(np.diff(local[20:]) <= 0)


def test_hold_planted_shifts_a_planted_foot_without_sliding_it():
    positions = standing_person()
    planted = PlantedFeet(positions, 20)
    labels = planted.labels
    assert (labels > 0).all() and len(np.unique(labels)) == 4  # both feet stand the whole clip
    move = np.zeros_like(positions)
    move[0, :, :, 0] = np.linspace(0.0, 0.4, T)[:, None]  # a correction that would drag the body sideways
    held = planted.hold(move)
    feet = held[0][:, FOOT_JOINTS]
    np.testing.assert_allclose(feet[..., 0], 0.2, atol=1e-9)  # each foot shifts by the stretch's mean
    np.testing.assert_allclose(held[0, :, 0], move[0, :, 0])  # the rest of the body moves as asked


def test_guidance_reaches_a_target_without_sliding_planted_feet():
    mean, std = feature_stats()
    positions = standing_person()
    x0 = np.zeros((1, T, D), np.float32)
    x0[..., :66] = (positions.reshape(1, T, 66) - mean[:66]) / std[:66]
    targets = np.zeros_like(positions)
    mask = np.zeros(positions.shape[:-1], bool)
    targets[0, 20, 0] = positions[0, 20, 0] + [0.3, 0.0, 0.0]
    mask[0, 20, 0] = True
    guided = joint_positions(SpatialGuidance(mean, std, targets, mask)(x0, 0.0), mean, std)
    assert np.linalg.norm(guided[0, 20, 0] - targets[0, 20, 0]) < 1e-3
    feet = guided[0][:, FOOT_JOINTS]
    assert np.ptp(feet[..., [0, 2]], axis=0).max() < 1e-6  # moved, not slid
    assert (foot_contacts(guided[0], 20) > 0).all()


def test_a_place_on_the_body_moves_the_joint_to_it_wherever_the_body_faces():
    mean, std = feature_stats()
    quarter_turn = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # facing +X: left is -Z
    positions = standing_person() @ quarter_turn + [1.0, 0.0, 2.0]
    x0 = np.zeros((1, T, D), np.float32)
    x0[..., :66] = (positions.reshape(1, T, 66) - mean[:66]) / std[:66]
    wrist, point = JOINT_INDEX["right_wrist"], [-0.25, 0.6, 0.35]  # right of, above and before the pelvis
    points, mask = np.zeros_like(positions), np.zeros(positions.shape[:-1], bool)
    points[0, 18:23, wrist], mask[0, 18:23, wrist] = point, True
    guidance = SpatialGuidance(mean, std, body_points=points, body_mask=mask)
    guided = joint_positions(guidance(x0, 0.0), mean, std)
    placed = positions[0, 18:23, 0] + [0.35, 0.6, 0.25]  # forward is +X, the right -Z's opposite
    assert np.linalg.norm(guided[0, 18:23, wrist] - placed, axis=-1).max() < 0.01
    np.testing.assert_allclose(guided[0, :, 0], positions[0, :, 0], atol=1e-6)  # the body stays
    rise = guided[0, :, wrist, 1] - positions[0, :, wrist, 1]
    assert rise[0] < 0.1 * rise[20] and np.all(np.diff(rise[:19]) > 0)  # the hand rises to it, smoothly


def test_a_joint_near_its_place_on_the_body_is_left_as_it_is():
    mean, std = feature_stats()
    positions = standing_person()
    x0 = np.zeros((1, T, D), np.float32)
    x0[..., :66] = (positions.reshape(1, T, 66) - mean[:66]) / std[:66]
    wrist, other = JOINT_INDEX["right_wrist"], JOINT_INDEX["left_wrist"]
    points, mask = np.zeros_like(positions), np.zeros(positions.shape[:-1], bool)
    # The right wrist's place 5 cm from where it hangs; the left wrist's up before the chest, 0.5 m off.
    points[0, 20, wrist] = positions[0, 20, wrist] - positions[0, 20, 0] + [0.0, 0.05, 0.0]
    points[0, 20, other] = [0.2, 0.3, 0.3]
    mask[0, 20, [wrist, other]] = True
    guidance = SpatialGuidance(mean, std, body_points=points, body_mask=mask, body_radius=0.1)
    guided = joint_positions(guidance(x0, 0.0), mean, std)
    np.testing.assert_allclose(guided[0, :, wrist], positions[0, :, wrist], atol=1e-6)  # within the radius
    place = positions[0, 20, 0] + points[0, 20, other]  # facing +Z: left is +X
    assert np.linalg.norm(guided[0, 20, other] - place) == pytest.approx(0.1, abs=0.01)  # brought to the radius


def test_dpm_solver_first_and_last_steps_are_ddim_and_the_rest_second_order():
    rng = np.random.default_rng(16)
    x0, x0_next, x_t, noise = rng.normal(size=(4, B, T, D)).astype(np.float32)
    ddim, dpm = DDIMSolver(), DPMSolverPP()
    assert list(dpm.timesteps(10)) == list(ddim.timesteps(10))
    assert dpm.posterior_variance(500, 400) == ddim.posterior_variance(500, 400)
    assert dpm.posterior_variance(0, -1) == 0
    for pred_noise in (None, noise):  # with and without a noise estimate of its own (explicit guidance)
        first = dpm.step(x0, 900, 800, x_t, pred_noise)
        np.testing.assert_array_equal(first.prev_sample, ddim.step(x0, 900, 800, x_t, pred_noise).prev_sample)
        assert first.prev_sample.dtype == np.float32 and first.state[0] == 900
    # The next step, given the first's state, extrapolates x0 in lambda: DPM-Solver++(2M) from x_t.
    state = dpm.step(x0, 900, 800, x_t).state
    ac = cosine_alphas_cumprod(1000)
    alpha, sigma = np.sqrt(ac), np.sqrt(1 - ac)
    lam = np.log(alpha / sigma)
    h, h_last = lam[700] - lam[800], lam[800] - lam[900]
    d = x0_next + h / (2 * h_last) * (x0_next - x0)
    expected = sigma[700] / sigma[800] * x_t - alpha[700] * np.expm1(-h) * d
    second = dpm.step(x0_next, 800, 700, x_t, state=state).prev_sample
    np.testing.assert_allclose(second, expected, rtol=1e-4, atol=1e-4)
    assert second.dtype == np.float32
    assert np.abs(second - ddim.step(x0_next, 800, 700, x_t).prev_sample).max() > 0.01
    # The last step (to alpha_bar 1, lambda infinite) is first order and lands on x0, whatever the state.
    np.testing.assert_array_equal(dpm.step(x0, 0, -1, x_t, state=state).prev_sample, x0)


def test_dpm_solver_is_closer_to_the_ode_solution_than_ddim_in_few_steps():
    denoise = smooth_gaussian_denoiser()
    run = lambda steps, solver=None: sample(denoise, (B, T, D), np.random.default_rng(17), steps, 1.0, solver=solver)
    reference = run(500)
    ddim_error = np.abs(run(10) - reference).mean()
    dpm_error = np.abs(run(10, DPMSolverPP()) - reference).mean()
    # Part of both errors is where the chains start (t=998 for the reference, t=900 for 10 steps), so the
    # margin is looser than the solvers' own difference.
    assert dpm_error < 0.8 * ddim_error


def test_dpm_solver_history_is_per_task():
    denoise = smooth_gaussian_denoiser()
    shared = DPMSolverPP()
    make = lambda seed, steps: SamplingTask((B, T, D), np.random.default_rng(seed), steps, 1.0, solver=shared)
    alone = []
    for seed, steps in ((18, 10), (19, 7)):
        task = make(seed, steps)
        while not task.done:
            task.advance(denoise(*task.model_input()))
        alone.append(task.x0)
    tasks = [make(18, 10), make(19, 7)]
    while not all(task.done for task in tasks):
        for task in tasks:
            if not task.done:
                task.advance(denoise(*task.model_input()))
    for task, x0 in zip(tasks, alone):
        np.testing.assert_array_equal(task.x0, x0)
    assert set(vars(shared)) == {"num_train_steps", "alphas_cumprod"}  # no state of any run


def test_explicit_guidance_reduces_target_error_with_dpm_solver():
    mean, std = feature_stats()
    targets, mask = random_targets(np.random.default_rng(9), mean, std)
    denoise = smooth_gaussian_denoiser()
    run = lambda guidance: sample(
        denoise, (B, T, D), np.random.default_rng(10), 20, 1.0, guidance, solver=DPMSolverPP()
    )
    free_x0 = run(None)
    guided_x0 = run(SpatialGuidance(mean, std, targets, mask))
    free = target_error(free_x0, mean, std, targets, mask)
    assert free > 0.5
    assert target_error(guided_x0, mean, std, targets, mask) < free / 20
    # As with DDIM the correction is re-denoised: the frame next to a controlled one moved along too.
    b, f, j = np.argwhere(mask[:, 1:-1])[0] + [0, 1, 0]
    position = lambda x, frame: joint_positions(x, mean, std)[b, frame, j]
    moved = lambda x, frame: position(x, frame) - position(free_x0, frame)
    pulled = moved(guided_x0, f)
    assert np.dot(moved(guided_x0, f + 1), pulled) > 0.5 * np.dot(pulled, pulled)
