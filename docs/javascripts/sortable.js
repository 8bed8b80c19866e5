// Sortable tables on the docs site: a click on a column's header sorts the table's rows by that
// column (again: the other way). A cell sorts by its leading number when it has one ("0.83 [0.71,
// 0.90]" by 0.83, "−0.2" by -0.2), else by its text; rows without a number sort last. No library.
(function () {
  function key(cell) {
    var text = cell.textContent.trim().replace(/\u2212/g, "-");
    var m = text.match(/^[+-]?(\d+\.?\d*|\.\d+)(e[+-]?\d+)?/i);
    return m ? { num: parseFloat(m[0]), text: text } : { num: null, text: text };
  }
  function compare(a, b) {
    if (a.num !== null && b.num !== null) return a.num - b.num;
    if (a.num !== null) return -1;
    if (b.num !== null) return 1;
    return a.text.localeCompare(b.text);
  }
  function sortBy(table, col, th) {
    var body = table.tBodies[0];
    if (!body) return;
    var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
    var rows = Array.prototype.slice.call(body.rows);
    var keyed = rows.map(function (r, i) { return { row: r, i: i, k: key(r.cells[col] || r.cells[0]) }; });
    keyed.sort(function (a, b) { return dir * compare(a.k, b.k) || a.i - b.i; });
    keyed.forEach(function (x) { body.appendChild(x.row); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (c) { c.removeAttribute("aria-sort"); });
    th.setAttribute("aria-sort", dir === 1 ? "ascending" : "descending");
  }
  function init() {
    document.querySelectorAll("article table").forEach(function (table) {
      if (!table.tHead || table.dataset.sortable) return;
      table.dataset.sortable = "1";
      Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
        th.style.cursor = "pointer";
        th.title = "sort by this column";
        th.addEventListener("click", function () { sortBy(table, col, th); });
      });
    });
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init); else init();
})();
