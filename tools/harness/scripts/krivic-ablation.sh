#!/usr/bin/env bash
# Why Krivic et al. loses the box in our world: Table 5.2 (30 runs a goal, the suite's seeds)
# for the Krivic baseline while one thing changes at a time:
#   - what the simulator decides: the bumper arc, the contact friction range, the box's centre of
#     friction (world files over the default world);
#   - the controller's gains (Krivic settings files);
#   - the start: the robot's offset along the pushed face and the box's heading (suite files).
# Each row is one `pushctl eval`; its results stay under OUT/<variant>/ (results.md has the
# "How the runs ended" table: reasons, time, relative heading and offset at the loss).
#
#   tools/harness/scripts/krivic-ablation.sh [OUT_DIR]      (default out/krivic-ablation)
#
# Writes OUT_DIR/ablation.md: success per goal and overall, and how the runs ended.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=${1:-out/krivic-ablation}
PUSHCTL=${PUSHCTL:-$PWD/target/release/pushctl}
SUITE=tools/harness/suites/table-5.2.toml
mkdir -p "$OUT/files"
F="$OUT/files"

world() { printf '%s\n' "$2" > "$F/$1.toml"; echo "--world $F/$1.toml"; }
gains() { printf '%s\n' "$2" > "$F/$1.krivic.toml"; echo "--krivic-config $F/$1.krivic.toml"; }
starts() { sed "$2" "$SUITE" > "$F/$1.suite.toml"; echo "--suite $F/$1.suite.toml"; }

# name | what changes | flags
variants=(
  "default|the default world, settings and starts|"
  "bumper-45|bumper arc ±45° (default ±35°)|$(world bumper-45 $'[robot]\nbumper_half_angle_deg = 45.0')"
  "bumper-90|bumper arc ±90°|$(world bumper-90 $'[robot]\nbumper_half_angle_deg = 90.0')"
  "mu-0.1|contact friction 0.10–0.15 (default 0.35–0.45)|$(world mu-0.1 $'[variability]\ncontact_friction = [0.1, 0.15]')"
  "mu-0.9|contact friction 0.9–1.0|$(world mu-0.9 $'[variability]\ncontact_friction = [0.9, 1.0]')"
  "cof-0|centre of friction at the centre (default within ±0.01 m)|$(world cof-0 $'[variability]\ncof_offset = 0.0')"
  "cof-0.03|centre of friction within ±0.03 m|$(world cof-0.03 $'[variability]\ncof_offset = 0.03')"
  "k_mu-0|K_μ 0 (default 1)|$(gains k_mu-0 'k_mu = 0.0')"
  "k_mu-2|K_μ 2|$(gains k_mu-2 'k_mu = 2.0')"
  "k_gamma-0|K_γ 0 (default 0.6)|$(gains k_gamma-0 'k_gamma = 0.0')"
  "k_gamma-1.2|K_γ 1.2|$(gains k_gamma-1.2 'k_gamma = 1.2')"
  "k_heading-1|heading gain 1, Eq 4.29 as written (default 1.5)|$(gains k_heading-1 'k_heading = 1.0')"
  "k_heading-3|heading gain 3|$(gains k_heading-3 'k_heading = 3.0')"
  "speed-0.25|pushing speed 0.25 m/s (default 0.35)|$(gains speed-0.25 'speed = 0.25')"
  "speed-0.5|pushing speed 0.5 m/s|$(gains speed-0.5 'speed = 0.5')"
  "offset-0.12|start offset within ±0.12 m (Table 4.2: ±L_box/2 = ±0.24)|$(starts offset-0.12 's/^y_r = .*/y_r = [-0.12, 0.12]/')"
  "offset-0|start offset 0|$(starts offset-0 's/^y_r = .*/y_r = [0.0, 0.0]/')"
  "heading-0|box heading 0 (Table 4.2: ±30°)|$(starts heading-0 's/^theta_o_deg = .*/theta_o_deg = [0.0, 0.0]/')"
  "centred|offset 0, box and robot headings 0|$(starts centred 's/^y_r = .*/y_r = [0.0, 0.0]/; s/^theta_o_deg = .*/theta_o_deg = [0.0, 0.0]/; s/^theta_r_deg = .*/theta_r_deg = [0.0, 0.0]/')"
  "centred-bumper-90|centred starts and a ±90° arc|$(starts centred2 's/^y_r = .*/y_r = [0.0, 0.0]/; s/^theta_o_deg = .*/theta_o_deg = [0.0, 0.0]/; s/^theta_r_deg = .*/theta_r_deg = [0.0, 0.0]/') --world $F/bumper-90.toml"
)

{
  echo "# Krivic et al. in Table 5.2: one change at a time (30 runs a goal, seeds 0–29)"
  echo
  echo "| variant | what changes | (3, 0) | (2, 1) | (4, 2) | (5.5, 2) | (3, -1) | (3, -1.5) | all | contact lost | abs. relative heading at loss, median [deg] |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|"
} > "$OUT/ablation.md"
for v in "${variants[@]}"; do
  IFS='|' read -r name what flags <<< "$v"
  echo "krivic ablation: $name" >&2
  # shellcheck disable=SC2086
  "$PUSHCTL" eval --methods krivic $flags --out "$OUT/$name" > /dev/null
  python3 - "$OUT/$name/results.json" "$name" "$what" >> "$OUT/ablation.md" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
runs = r["runs"]
per_goal = " | ".join(f"{a['success_rate']:.2f}" for a in r["results"])
lost = [x for x in runs if x["outcome"] == "contact_lost"]
angles = sorted(abs(x["contact_loss"]["relative_heading_deg"]) for x in lost if x.get("contact_loss"))
median = f"{angles[len(angles) // 2]:.1f}" if angles else "–"
ok = sum(x["success"] for x in runs) / len(runs)
print(f"| {sys.argv[2]} | {sys.argv[3]} | {per_goal} | {ok:.2f} | {len(lost)} of {len(runs)} | {median} |")
PY
done
cat "$OUT/ablation.md"
