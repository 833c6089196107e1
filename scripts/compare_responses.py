#!/usr/bin/env python3
# Sends the same REST requests (estimate with 4 simulated beams, hold-out,
# ground truth, float32 maps and coloured clouds; estimate without GDC with a
# sparsified cloud; a PLY artefact; correct on the reference maps) to two
# running servers and compares the answers, timings and GDC stage times
# aside. Usage: start two servers on 18080 and 28080, then run this from the
# checkout root with ../shared beside it.
import json, subprocess, sys
K='../shared/kitti/odometry'
R='../shared/reference/psmnet_depth'
def call(port, path, parts, rid):
    args=['curl','-s','-H',f'x-request-id: {rid}']
    for k,v in parts: args+=['-F',f'{k}={v}']
    args.append(f'http://127.0.0.1:{port}{path}')
    out=subprocess.run(args,capture_output=True).stdout
    return out
def strip(j):
    j=json.loads(j)
    j.pop('timings',None)
    d=j.get('gdc_diagnostics')
    if d:
        for k in list(d):
            if k.startswith('ms_'): d.pop(k)
    return j
cases=[]
for fid in ['000000','050004','090008']:
    base=[('left',f'@{K}/image_2/{fid}.png'),('right',f'@{K}/image_3/{fid}.png'),('calib',f'@{K}/calib/{fid}.txt')]
    cases.append(('/v1/estimate', base+[('lidar',f'@{K}/velodyne/{fid}.bin'),('ground_truth',f'@{K}/velodyne/{fid}.bin'),('options','{"simulate_beams":4,"holdout_fraction":0.2,"outputs":{"points":true,"depth_format":"float32","cloud_colour":true}}')], f'e{fid}'))
    cases.append(('/v1/estimate', base+[('options','{"gdc":false,"outputs":{"points":true,"sparsify_width":512}}')], f'n{fid}'))
    cases.append(('/v1/estimate?output=points_ply', base+[('lidar',f'@{K}/velodyne/{fid}.bin'),('options','{"simulate_beams":4,"outputs":{"cloud_colour":true}}')], f'p{fid}'))
    cases.append(('/v1/correct', [('depth',f'@{R}/{fid}.npy'),('calib',f'@{K}/calib/{fid}.txt'),('lidar',f'@{K}/velodyne/{fid}.bin'),('ground_truth',f'@{K}/velodyne/{fid}.bin'),('left',f'@{K}/image_2/{fid}.png'),('options','{"simulate_beams":4,"outputs":{"points":true,"cloud_colour":true}}')], f'c{fid}'))
same=0
for path,parts,rid in cases:
    a=call(18080,path,parts,rid); b=call(28080,path,parts,rid)
    if 'output=' in path:
        ok = a==b and len(a)>1000
    else:
        ja,jb=strip(a),strip(b)
        ok = ja==jb and 'error' not in ja
        if not ok:
            for k in set(ja)|set(jb):
                if ja.get(k)!=jb.get(k): print('  differs:',k, str(ja.get(k))[:200], '|', str(jb.get(k))[:200])
    print(rid, path, 'same' if ok else 'DIFFERENT', len(a), len(b))
    same+=ok
print(f'{same}/{len(cases)} identical')
