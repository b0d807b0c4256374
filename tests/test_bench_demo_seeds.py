"""bench/demo_seeds.py's docs folder: the first seed's report with every picture it links, links renamed."""

import re


def test_the_docs_folder_holds_the_report_and_every_picture_it_links(bench_script, tmp_path):
    seeds = bench_script("demo_seeds")
    demo = tmp_path / "seed0"
    links = []
    for i, source in enumerate(seeds.PICTURES):
        (demo / source).parent.mkdir(parents=True, exist_ok=True)
        (demo / source).write_bytes(b"\x89PNG " + bytes([i]))
        links.append(f"![picture {i}]({source})")
    (demo / "report.md").write_text("# savo demo report\n\n" + "\n".join(links) + "\n")
    seeds.write_docs(demo, tmp_path / "docs")
    report = (tmp_path / "docs" / "report.md").read_text()
    linked = re.findall(r"\]\(([^)]+)\)", report)
    assert linked == ["trajectories.png", "depth_strip.png", "loss_curves_full.png", "loss_curves_sfmlearner.png"]
    for i, name in enumerate(linked):
        assert (tmp_path / "docs" / name).read_bytes() == b"\x89PNG " + bytes([i])
