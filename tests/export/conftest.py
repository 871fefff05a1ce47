import pytest
from projection_fixtures import make_dataset, survey_path

from autolabel.stages.project import project_dataset
from autolabel.stages.sampling import Sampling
from autolabel.stages.scene import SceneOptions
from autolabel.stages.split import split_dataset
from autolabel.stages.views import views_dataset


@pytest.fixture(scope="session")
def split_ds(tmp_path_factory):
    """A small labelled dataset with views, its three posed frames dealt to train, val, test."""
    root = make_dataset(tmp_path_factory.mktemp("export") / "ds")
    project_dataset(root, scene=SceneOptions(field=survey_path(root)))
    views_dataset(root, Sampling(fov_deg=90, yaw_deg=(-20.0, 20.0), width=48, height=36))
    split_dataset(root, "section", section_length=1.0, guard=0.0, seed=0)
    return root


@pytest.fixture(autouse=True)
def _offline(monkeypatch):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
