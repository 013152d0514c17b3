"""bench.ncu_summary reads `ncu --csv --page details` output: one row a profiled launch with its
kernel's short name and the bound-telling metrics, skipping lines that are not the CSV; a report
without launches (e.g. ncu's counter-permission error) is said so, not parsed as empty."""
from bench import ncu_summary

HEADER = ('"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream","Block Size",'
          '"Grid Size","Device","CC","Section Name","Metric Name","Metric Unit","Metric Value"')


def line(launch, kernel, section, metric, unit, value):
    return (f'"{launch}","42","python3","127.0.0.1","{kernel}","1","7","(256, 1, 1)","(3907, 1, 1)","0","9.0",'
            f'"{section}","{metric}","{unit}","{value}"')


def test_one_row_a_launch_with_its_metrics(tmp_path):
    csr, sliced = "plain_pass_0a1b2c3d_cuda_kernel_forward", "sliced_pass_99ffee00_cuda_kernel_forward"
    text = "\n".join([
        "[    3.1s] a line the profiled bench printed",
        "==PROF== Connected to process 42",
        HEADER,
        line(0, csr, "GPU Speed Of Light Throughput", "Duration", "us", "157.02"),
        line(0, csr, "GPU Speed Of Light Throughput", "DRAM Throughput", "%", "71.3"),
        line(0, csr, "Memory Workload Analysis", "L2 Hit Rate", "%", "64.2"),
        line(0, csr, "Occupancy", "Achieved Occupancy", "%", "88.1"),
        line(1, sliced, "GPU Speed Of Light Throughput", "Duration", "us", "127.61"),
        line(1, sliced, "Memory Workload Analysis", "L1/TEX Hit Rate", "%", "35.0"),
        line(1, sliced, "Launch Statistics", "Registers Per Thread", "register/thread", "40"),
        "==PROF== Disconnected from process 42",
    ])
    rows, other = ncu_summary.read_report(text)
    assert other == ["[    3.1s] a line the profiled bench printed", "==PROF== Connected to process 42"]
    assert [r["kernel"] for r in rows] == ["plain_pass", "sliced_pass"]
    assert rows[0]["duration"] == "157.02 us" and rows[0]["DRAM %"] == "71.3 %" and rows[0]["L2 hit %"] == "64.2 %"
    assert rows[1]["L1 hit %"] == "35.0 %" and "DRAM %" not in rows[1]
    table = ncu_summary.format_table(rows)
    assert table.splitlines()[0].split()[:3] == ["id", "kernel", "duration"] and "127.61 us" in table
    report = tmp_path / "r.csv"
    report.write_text(text)
    assert ncu_summary.main([str(report), "--json", str(tmp_path / "r.json")]) == 0
    assert (tmp_path / "r.json").read_text().count('"kernel"') == 2


def test_a_report_without_launches_says_what_ncu_said(tmp_path, capsys):
    report = tmp_path / "r.csv"
    report.write_text("==ERROR== ERR_NVGPUCTRPERM - The user does not have permission to access NVIDIA GPU "
                      "Performance Counters on the target device 0.\n")
    assert ncu_summary.main([str(report)]) == 1
    assert "ERR_NVGPUCTRPERM" in capsys.readouterr().out
