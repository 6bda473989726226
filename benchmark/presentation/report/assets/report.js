/* scrbench report: sortable tables, row filters, class toggles. No dependencies, nothing loaded. */
"use strict";
(function () {
  function sortKey(row, index) {
    const cell = row.cells[index];
    if (!cell) { return ""; }
    return cell.dataset.sort !== undefined ? cell.dataset.sort : cell.textContent.trim();
  }

  function asNumber(text) {
    if (text === "") { return null; }
    const value = Number(text);
    return Number.isNaN(value) ? undefined : value;
  }

  function sortTable(table, index, header) {
    const body = table.tBodies[0];
    const ascending = header.getAttribute("aria-sort") !== "ascending";
    table.querySelectorAll("thead th[aria-sort]").forEach(function (th) { th.removeAttribute("aria-sort"); });
    header.setAttribute("aria-sort", ascending ? "ascending" : "descending");
    const rows = Array.from(body.rows).map(function (row, position) {
      return { row: row, key: sortKey(row, index), position: position };
    });
    const numeric = rows.every(function (r) { return asNumber(r.key) !== undefined; });
    rows.sort(function (a, b) {
      let order;
      if (numeric) {
        const x = asNumber(a.key), y = asNumber(b.key);
        if (x === null || y === null) {   // empty cells last, whichever the direction
          return (x === null) - (y === null) || a.position - b.position;
        }
        order = x === y ? 0 : (x < y ? -1 : 1);
      } else {
        order = a.key.localeCompare(b.key, undefined, { numeric: true, sensitivity: "base" });
      }
      return (ascending ? order : -order) || a.position - b.position;
    });
    rows.forEach(function (r) { body.appendChild(r.row); });
  }

  document.querySelectorAll("table.sortable").forEach(function (table) {
    if (!table.tHead || !table.tBodies.length) { return; }
    const headerRow = table.tHead.rows[table.tHead.rows.length - 1];
    Array.from(headerRow.cells).forEach(function (th, index) {
      if (th.classList.contains("nosort")) { return; }
      const button = document.createElement("button");
      button.type = "button";
      button.className = "sort";
      button.title = "sort by this column";
      while (th.firstChild) { button.appendChild(th.firstChild); }
      th.appendChild(button);
      button.addEventListener("click", function () { sortTable(table, index, th); });
    });
  });

  document.querySelectorAll("input[data-filter]").forEach(function (input) {
    const table = document.getElementById(input.dataset.filter);
    if (!table) { return; }
    input.addEventListener("input", function () {
      const query = input.value.trim().toLowerCase();
      Array.from(table.tBodies).forEach(function (body) {
        Array.from(body.rows).forEach(function (row) {
          row.hidden = query !== "" && !row.textContent.toLowerCase().includes(query);
        });
      });
    });
  });

  document.querySelectorAll("input[data-toggle]").forEach(function (box) {
    const target = document.getElementById(box.dataset.toggle);
    if (!target) { return; }
    const apply = function () { target.classList.toggle(box.dataset.toggleClass, box.checked); };
    box.addEventListener("change", apply);
    apply();
  });
})();
