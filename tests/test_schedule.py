"""Scheduled re-generation: the deployment carries the schedule and the run's parameters."""

from __future__ import annotations

import os

from da2_tasks.config import load_config
from flows.schedule import dataset_deployment, scheduled_dataset
from tests.helpers import run_da2


def test_deployment_runs_the_dataset_flow_on_the_schedule_into_the_warehouse(tmp_path):
    config = load_config("tiny", seed=3)
    environ = dict(os.environ)
    deployment = dataset_deployment(
        tmp_path / "wh", config, tmp_path, "tiny", "0 3 * * *", tasks="object"
    )
    assert deployment.flow_name == scheduled_dataset.name  # it runs run_dataset
    assert [s.schedule.cron for s in deployment.schedules] == ["0 3 * * *"]
    parameters = deployment.parameters
    assert parameters["warehouse"] == str((tmp_path / "wh").resolve())
    assert parameters["meshes"] == str(tmp_path.resolve()) and parameters["preset"] == "tiny"
    assert parameters["config"] == config.to_dict() and parameters["tasks"] == "object"
    assert dict(os.environ) == environ  # the serving process's environment is left alone


def test_serve_refuses_without_a_prefect_server(tmp_path, isolated_prefect_env):
    args = ["serve", "--cron", "0 3 * * *", "--warehouse", str(tmp_path / "wh")]
    result = run_da2(args, isolated_prefect_env)
    assert result.returncode == 2 and "need a running Prefect server" in result.stderr
