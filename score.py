import csv, sys
for fn, gtf in zip(sys.argv[1::2], sys.argv[2::2]):
    gt = {}
    for r in csv.DictReader(open(gtf)): gt[int(r['frame'])] = gt.get(int(r['frame']), 0) + 1
    rows = list(csv.DictReader(open(fn)))
    ok = [int(r['n']) == gt.get(int(r['frame']), 0) for r in rows]
    pm = [max(float(v) for k, v in r.items() if k.startswith('p') and k[1:].isdigit()) for r in rows]
    conf = [o for o, p in zip(ok, pm) if p >= 0.9]
    print(fn, 'exact %.2f' % (sum(ok) / len(ok)), 'P>=0.9: %d frames, right %d' % (len(conf), sum(conf)), 'wrong', [(r['frame'], r['n'], gt.get(int(r['frame']), 0)) for r, o in zip(rows, ok) if not o][:10])
