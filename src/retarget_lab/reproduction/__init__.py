"""The reproduction report of Costigan, Prasad & McDonnell (2014), along the paper's claims:

- `rules`: one pure verdict rule per sentence of the paper (quoted), on plain numbers;
- `runs`: the experiments over seeds on one session (`measure_session`) as tidy tables;
- `claims`: each claim's numbers per seed, their median [min-max] and the rule's verdict;
- `sweeps`: the claims a user's finished sweeps speak to (`--paper SWEEP_DIR...`);
- `figures`: the analogues of figures 5-12; `render`: report.md.

`retarget_lab.reproduction.report.paper_report` runs them all (`retarget-lab-report --paper`).
"""
