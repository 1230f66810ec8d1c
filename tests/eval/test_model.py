"""InferenceModel's ego-motion: the packed VO path gives the training network's motion."""

import torch

from asanet import networks
from asanet.eval import InferenceModel
from asanet.geometry import pose_vector_to_matrix
from asanet.train.config import load_config


def frame_pair(seed=0, size=(96, 64)):
    generator = torch.Generator().manual_seed(seed)
    return tuple(torch.rand(2, 3, size[1], size[0], generator=generator) for _ in range(2))


def test_relative_motion_is_the_motion_net_pose_through_the_packed_path():
    model = InferenceModel.untrained(size=(96, 64))
    earlier, later = frame_pair()
    path = model.ego_motion_path()
    assert isinstance(path, networks.PackedEgoMotionPath) and model.ego_motion_path() is path
    with torch.no_grad():
        _, pose_vector, _ = model.system.motion_net(*(x.contiguous(memory_format=torch.channels_last)
                                                      for x in (earlier, later)))
    got = model.relative_motion(earlier, later)
    assert got.dtype == torch.float64 and got.shape == (2, 4, 4)
    torch.testing.assert_close(got, pose_vector_to_matrix(pose_vector.double()), rtol=1e-4, atol=1e-6)


def test_a_posenet_runs_its_own_ego_motion():
    config = load_config("small", {"model": {"pose_network": "resnet"}, "data": {"size": [96, 64]},
                                   "schedule": {"phases": [1], "epochs_per_phase": [1]}})
    model = InferenceModel.untrained(config)
    earlier, later = frame_pair(1)
    with torch.no_grad():
        _, pose_vector = model.system.motion_net.ego_motion(earlier.contiguous(memory_format=torch.channels_last),
                                                            later.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(model.relative_motion(earlier, later), pose_vector_to_matrix(pose_vector.double()))
